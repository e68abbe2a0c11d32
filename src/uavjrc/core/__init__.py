"""The model and its physics: parameters, channel, equations, the constraint checks, errors and I/O helpers.

Nothing here imports another package of uavjrc (tests/test_architecture.py keeps it so).
"""
