"""The shipped study protocols, in the package as app.study_protocols (app/shipped.py)."""
