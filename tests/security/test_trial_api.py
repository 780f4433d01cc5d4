"""The trial API a participant can reach shows no more than their view."""

from __future__ import annotations

from app.live.manager import DEFAULT_AUTONOMY
from tests.security.conftest import client


def test_the_participant_trial_api_hides_seed_autonomy_and_hidden_events(make_app, query):
    app = make_app()
    c = client(app)
    token = c.get("/play?seed=424242", follow_redirects=False).headers["location"].rsplit("/")[-1]
    body = c.get(f"/api/trials/{token}").json()
    assert set(body) == {
        "token", "status", "status_reason", "kind", "tick", "time", "n_inputs",
        "n_relational_events", "outcome", "replaced_by",
    }  # fmt: skip
    text = c.get(f"/api/trials/{token}").text
    assert "424242" not in text and "seed" not in text and "autonomy" not in text
    assert str(DEFAULT_AUTONOMY["R1"]) not in text
    assert query("select seed from trials where token = :t", t=token) == [(424242,)]
