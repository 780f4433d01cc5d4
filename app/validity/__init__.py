"""Validation of the trust filter against known latent trust (``sartrust validate``,
``bench/validity.py``): synthetic participants (generators), baselines and metrics.

Apart from app.trust so that the trust model stays free of the game and the participant model,
which the validation drives.
"""
