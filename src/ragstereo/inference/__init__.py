"""Loaded models and everything that answers with them: the Python interface, strips and scale, adaptation, streaming, ONNX export, depth and point clouds, SGBM."""
