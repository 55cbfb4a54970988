"""API routers, one per resource; mounted under /api/v1 by backend.app."""
