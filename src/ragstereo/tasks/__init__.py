"""What each task computes from a prediction: its losses and its metrics."""
