"""Adaptive backstepping control with an RNN uncertainty observer for a DJI Matrice 100."""

__version__ = '0.1.0'
