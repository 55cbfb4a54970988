"""gantrycal calibration service (FastAPI): create_app(settings) in backend.app."""
