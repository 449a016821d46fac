"""Pose-regression models: cards, small shipped ONNX models, training and export code."""
