"""One validity cell as ``sartrust validate`` runs it, and the pilot's trust-dynamics fit it used.

Runs ``sartrust validate`` with the given arguments (its rows on stdout, as the command prints
them), then prints to stderr the pilot's fit of trust-dynamics behind each cell's rows: the
chosen command weight, the held-out scores, and the fit's log posterior, evaluations, L-BFGS-B
runs and whether it converged (app.trust.dynamics_fit.fit_dynamics). The figures of
docs/validity.md, "The fit converges".

Run:  .venv/bin/python bench/cell_fit.py --generators hawkes --commands 50 --participants 12 \
          --model recommended
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.cli import main as cli_main  # noqa: E402
from app.trust import dynamics_fit  # noqa: E402

_choose = dynamics_fit.choose_command_weight


def _reporting(*args, **kwargs):  # the same choice, its fit described on stderr
    choice = _choose(*args, **kwargs)
    f = choice.fit
    print(
        f"pilot fit: weight {choice.weight:g} (held-out scores "
        + ", ".join(f"{w:g}: {s:.3f}" for w, s in choice.scores.items())
        + f"); log posterior {f.log_posterior:.3f}, {f.evaluations} evaluations, "
        f"{getattr(f, 'runs', 1)} runs, converged {f.converged}",
        file=sys.stderr,
        flush=True,
    )
    return choice


if __name__ == "__main__":
    dynamics_fit.choose_command_weight = _reporting
    sys.exit(cli_main(["validate", *sys.argv[1:]]))
