"""The admission decision: whether a visitor may see the consent page. Pure.

The check page (``templates/study/admission.html``, ``static/js/admission.js``) reports the
device: whether it has a fine pointer or hover (a mouse or trackpad, so a computer with a
keyboard), its touch points, the window's inner size and the median round trip of a few
requests to the server. The report travels in the form's ``adm_*`` fields, to the check and
again with the consent, and the server judges it each time; the browser comes from the
request's ``User-Agent``; the earlier studies from the database.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ua_parser import parse as parse_user_agent

from app.study.protocol.admission import Admission

#: the form fields of the device report (all required when the protocol needs the check)
REPORT_FIELDS = ("adm_fine_pointer", "adm_hover", "adm_touch_points", "adm_width", "adm_height",
                 "adm_rtt")  # fmt: skip


@dataclass(frozen=True, slots=True)
class DeviceReport:
    fine_pointer: bool
    hover: bool
    touch_points: int
    width: int
    height: int
    rtt_ms: float | None  # None: not measured

    @property
    def keyboard(self) -> bool:
        """A computer (mouse or trackpad: a fine pointer or hover), not a touch-only device."""
        return self.fine_pointer or self.hover

    def fields(self) -> dict[str, str]:
        """The report as the form carries it."""
        return {
            "adm_fine_pointer": "1" if self.fine_pointer else "0",
            "adm_hover": "1" if self.hover else "0",
            "adm_touch_points": str(self.touch_points),
            "adm_width": str(self.width),
            "adm_height": str(self.height),
            "adm_rtt": "" if self.rtt_ms is None else f"{self.rtt_ms:g}",
        }


def _int(text: str | None, low: int, high: int) -> int | None:
    if text is None or not text.isascii() or not text.isdigit() or len(text) > 6:
        return None
    value = int(text)
    return value if low <= value <= high else None


def parse_report(form: Mapping[str, str]) -> DeviceReport | None:
    """The device report of a form, or None when it is missing or malformed (never checked)."""
    flags = [form.get("adm_fine_pointer"), form.get("adm_hover")]
    if any(f not in ("0", "1") for f in flags):
        return None
    touch = _int(form.get("adm_touch_points"), 0, 1000)
    width = _int(form.get("adm_width"), 1, 100_000)
    height = _int(form.get("adm_height"), 1, 100_000)
    if touch is None or width is None or height is None:
        return None
    rtt_text = form.get("adm_rtt", "")
    rtt: float | None = None
    if rtt_text:
        try:
            rtt = float(rtt_text)
        except ValueError:
            return None
        if not 0 <= rtt <= 600_000:
            return None
    return DeviceReport(flags[0] == "1", flags[1] == "1", touch, width, height, rtt)


def browser_family(user_agent: str) -> str | None:
    """The browser's family as ua-parser names it (``Chrome``, ``Firefox``, ...), or None."""
    found = parse_user_agent(user_agent or "").user_agent
    return found.family if found is not None else None


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why a visitor is turned away: the rule, the log's words and what the page shows."""

    rule: str
    reason: str  # for visitor_outcomes (at most 64 characters)
    details: dict[str, Any]


def judge(
    admission: Admission,
    *,
    user_agent: str,
    report: DeviceReport | None,
    earlier_study: str | None,
    device: bool = True,
) -> Refusal | None:
    """The first rule the visitor fails (in :data:`RULES` order), or None: admitted.

    `earlier_study` names the excluded earlier study their PROLIFIC_PID took part in. Without
    `device` only the rules the server checks alone are judged (the browser, earlier studies):
    the check page has not run yet."""
    if earlier_study is not None:
        return Refusal("earlier_study", f"earlier_study: took part in {earlier_study}"[:64], {})
    if admission.browsers is not None:
        family = browser_family(user_agent)
        name = (family or "").lower()
        if family is None or not any(b.strip().lower() in name for b in admission.browsers):
            return Refusal(
                "browser", f"browser: {family or 'unknown'}"[:64],
                {"browser": family or "unknown", "browsers": admission.browsers},
            )  # fmt: skip
    if not device or not admission.needs_check:
        return None
    if report is None:
        return Refusal("unchecked", "unchecked: no device report", {})
    if admission.keyboard and not report.keyboard:
        return Refusal(
            "keyboard", f"keyboard: touch-only device ({report.touch_points} touch points)",
            {"touch_points": report.touch_points},
        )  # fmt: skip
    need = admission.min_viewport
    if need is not None and (report.width < need.width or report.height < need.height):
        return Refusal(
            "viewport", f"viewport: {report.width}x{report.height} below {need.width}x{need.height}",
            {"width": report.width, "height": report.height, "min_width": need.width,
             "min_height": need.height},
        )  # fmt: skip
    limit = admission.max_rtt_ms
    if limit is not None and (report.rtt_ms is None or report.rtt_ms > limit):
        shown = "not measured" if report.rtt_ms is None else f"{report.rtt_ms:g} ms"
        return Refusal(
            "rtt", f"rtt: {shown} above {limit:g} ms", {"rtt": report.rtt_ms, "max_rtt": limit}
        )
    return None


__all__ = [
    "REPORT_FIELDS",
    "DeviceReport",
    "Refusal",
    "browser_family",
    "judge",
    "parse_report",
]
