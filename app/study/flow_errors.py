"""What the participant flow refuses: a request that does not fit where the participant is, and
answers that are out of range, malformed or missing."""

from __future__ import annotations

from collections.abc import Mapping


class FlowError(Exception):
    """The request does not fit where the participant is (wrong page, finished, ...)."""

    status = 409


class AnswerError(FlowError):
    """Answers that are out of range, malformed or missing: `errors` maps field to message."""

    status = 422

    def __init__(self, errors: Mapping[str, str]) -> None:
        self.errors = dict(errors)
        super().__init__("; ".join(f"{k}: {v}" for k, v in self.errors.items()))


__all__ = ["AnswerError", "FlowError"]
