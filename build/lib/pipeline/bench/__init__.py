"""Benchmarks (`droplets bench`): figures against baselines measured in the same run; never
imported by the stages."""
