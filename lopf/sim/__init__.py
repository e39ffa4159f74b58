"""Simulated spinning-LiDAR worlds with exact ground truth."""
