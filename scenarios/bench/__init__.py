"""Benchmarks: ratios against a baseline or a peer in the same run."""
