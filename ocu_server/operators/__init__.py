"""Simulated operators that drive a Trial through the same command interface as a browser."""
