"""Tables, plots and studies, read from results only."""
