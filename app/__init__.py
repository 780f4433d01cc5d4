"""SARTrust: a human-robot teaming study platform with live Bayesian relational event trust inference."""

__version__ = "0.1.0"
