"""The backend's fixtures (a fresh app per test, the simulated session as files)."""

from tests.backend.conftest import client, sim_files, upload_client  # noqa: F401
