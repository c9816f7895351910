"""Experiments on the robot and the docs' tables they generate."""
