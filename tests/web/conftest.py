"""The live server's fixtures (an app on a temporary SQLite file through TestClient)."""

from tests.live.conftest import client, db_url, make_client, query  # noqa: F401
