"""The taught core (chapters 1-7): model, linearization, discretization, prediction, QP, the controllers.

Imports nothing of the package's other layers (``tests/test_layers.py``).
"""
