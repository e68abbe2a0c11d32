"""Experiments built on :func:`uavjrc.solve`: method comparison and the paper's evaluation."""
