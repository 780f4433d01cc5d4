"""The FastAPI application: config, app factory, routers."""
