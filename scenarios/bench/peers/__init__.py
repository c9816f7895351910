"""Peer implementations run side by side with ours, each in its own environment."""
