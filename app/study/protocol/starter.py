"""``sartrust protocol new NAME``: a commented starter protocol.

The starter sets only what most studies change (name, texts, trials, completion) and names
every other section in comments, with the paper's values as the defaults they fall back to
(docs/study.md, "Protocol reference", lists every setting). It is validated by the same loader
as any protocol before it is written, so the file a lab starts from always loads.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from app.study.protocol.loader import parse_protocol

#: a protocol's name as the starter accepts it: it names the study in the data and the file
NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,62}")

STARTER = """\
# Study protocol {name!r}, written by `sartrust protocol new`. Every setting left out takes the
# value of the paper's study (Li & Zhang 2024; the shipped li-zhang-2024.yaml spells them all
# out, docs/study.md "Protocol reference" describes each). Uncomment and change what differs.
# Check the file with:   sartrust protocol check {file}
# Run it with:           sartrust serve --protocol {file}
schema_version: 1
name: {name}                  # the study's name in the data: a new study, a new name
description: >-
  What this study compares, in a sentence or two (shown on the console).

texts:
  title: Search and rescue with robots
  # consent: >-
  #   The consent text your ethics board approved (shown before anything is recorded).
  # instructions: >-
  #   How the game works, shown before the practice.

practice:
  min_trials: 1                # the participant chooses when to stop, within these
  max_trials: 5
  # autonomies: [0.9, 0.1]     # the two robots' autonomy during practice

main:
  trials_per_condition: 6
  # conditions:                # order counterbalanced over completers (balanced Latin square)
  #   - id: baseline
  #     strategy: baseline         # baseline | trust_preserved
  #     label: Team A
  #   - id: trust_preserved
  #     strategy: trust_preserved
  #     label: Team B
  # scenario_seeds: null       # null: scenarios drawn per participant, met in every condition
  # dropout_after_minutes: 60.0

# game:                        # the search-and-rescue game (durations in game seconds)
#   time_limit: 300.0
#   explosion_time_min: 150.0
#   explosion_time_max: 240.0
#   n_buildings: 6

# trust:                       # the trust model, online filter and grounding
#   window: 10.0               # s between trust updates
#   risk: mean                 # mean | meanvar:beta | var:a | cvar:a

# autonomy:
#   repair:                    # each repair strategy switchable
#     explanation: true
#     seek_confirmation: true
#     convey_uncertainty: true
#     show_critical_states: true
#     apology: true
#     denial: false

# Optional blocks, off by default:
# demographics: {{enabled: true}}
# trust_probe: {{enabled: true}}        # after every main-phase trial, per robot
# nasa_tlx: {{enabled: true}}           # raw TLX after each condition
# attention_checks: {{enabled: true, max_failures: 0, on_exclusion: flag}}

completion:
  code: null                   # null: a code per participant; or one code (Prolific style)
  redirect_url: null           # e.g. https://app.prolific.com/submissions/complete?cc={{code}}

# Every other way a participation ends, each with its own code (add it on Prolific with the
# same action) and/or redirect; without a code the page says to return the submission:
# outcomes:
#   failed_attention: {{code: null, action: review}}    # approve | screen_out | return | review
#   timed_out: {{code: null, action: return}}           # idle for main.dropout_after_minutes
#   withdrawn: {{code: null, action: return}}
#   screened_out: {{code: null, action: screen_out}}
#   study_full: {{code: null, action: return}}

# Who may take part, checked before consent (the others meet outcome screened_out):
# admission:
#   keyboard: true             # a mouse or trackpad: touch-only devices are turned away
#   min_viewport: {{width: 1024, height: 600}}  # null: any window
#   browsers: null             # e.g. [chrome, firefox, safari, edge]
#   max_rtt_ms: null           # e.g. 500 (median round trip the check page measures)
#   exclude_studies: []        # e.g. [pilot-2025-03]: its participants may not take part

# A game whose participant stays disconnected, after grace_seconds (null: live.pause_limit):
# on_disconnect:
#   practice: {{grace_seconds: null, action: invalid}}   # invalid | robots | failure | end
#   main: {{grace_seconds: null, action: invalid, outcome: timed_out}}

# withdrawal:
#   data: keep                 # keep (flagged withdrawn) | delete (answers and logs erased)
"""


def starter_text(name: str, file: str) -> str:
    """The starter protocol named ``name`` (as written to ``file``); ValueError on a bad name."""
    if not NAME.fullmatch(name):
        raise ValueError(
            f"{name!r} is not a protocol name: use 1-63 lower-case letters, digits, '.', '_' or "
            "'-', starting with a letter or digit"
        )
    text = STARTER.format(name=name, file=file)
    parse_protocol(text, file)  # the starter must load; a failure here is a bug of this module
    return text


def write_starter(name: str, out: str | None = None) -> int:
    """``sartrust protocol new``: write the starter to ``out`` (default ``NAME.yaml``); an exit
    status."""
    path = Path(out if out is not None else f"{name}.yaml")
    try:
        text = starter_text(name, str(path))
    except ValueError as exc:
        print(f"sartrust protocol new: {exc}", file=sys.stderr)
        return 2
    try:
        with path.open("x", encoding="utf-8") as f:  # never overwrite a protocol
            f.write(text)
    except FileExistsError:
        print(f"sartrust protocol new: {path} exists; choose another --out", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sartrust protocol new: cannot write {path}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}; edit it, check it with: sartrust protocol check {path}")
    return 0


__all__ = ["NAME", "STARTER", "starter_text", "write_starter"]
