"""Test support shared by `tests/` and `droplets refs`: image-comparison statistics and cases."""
