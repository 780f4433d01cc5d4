"""Static files (CSS, JavaScript, images), shipped in the package as app.static (app/shipped.py)."""
