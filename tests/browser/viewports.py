"""The window sizes the participant-facing pages are checked at: a laptop and a phone."""

VIEWPORTS = {"desktop": (1280, 720), "phone": (390, 844)}
