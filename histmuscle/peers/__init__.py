"""Peer implementations run side by side with histmuscle (each in its own process)."""
