"""The exception and warning tree of the trust model.

```
TrustModelError                 base of everything raised on purpose by app.trust
├── DataError (ValueError)      a bad input file or record: names the file, line and problem
├── EmptyRiskSetError           nothing to fit: no modelled event or no time at risk
├── NotIdentifiableError        a coefficient cannot be estimated from these data
│                               (e.g. "trust not identifiable": equal reported trusts)
├── SeparationError             the likelihood has no finite maximum (a coefficient runs off)
├── SingularHessianError        the (penalised) Hessian is not negative definite at the end
├── ConvergenceError            Newton–Raphson stopped without meeting its tolerances
└── NumericalError              an overflow that would otherwise have produced NaN or inf
ConvergenceWarning (UserWarning)  issued instead of ConvergenceError when asked to warn
```
"""

from __future__ import annotations


class TrustModelError(Exception):
    """Base class of the errors app.trust raises on purpose."""


class DataError(TrustModelError, ValueError):
    """A bad input: `file`, `line` (1-based, the header is line 1) and `problem`."""

    def __init__(self, problem: str, file: str | None = None, line: int | None = None) -> None:
        self.problem = problem
        self.file = file
        self.line = line
        where = ""
        if file is not None:
            where = f"{file}"
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + problem)


class EmptyRiskSetError(TrustModelError):
    """No modelled events, or no time at risk, so there is nothing to fit."""


class NotIdentifiableError(TrustModelError):
    """A coefficient is not identifiable from the data; `statistic` names it."""

    def __init__(self, message: str, statistic: str | None = None) -> None:
        self.statistic = statistic
        super().__init__(message)


class SeparationError(TrustModelError):
    """The log-likelihood has no finite maximiser (a coefficient diverges); `statistic` names it."""

    def __init__(self, message: str, statistic: str | None = None) -> None:
        self.statistic = statistic
        super().__init__(message)


class SingularHessianError(TrustModelError):
    """The Hessian is singular (or not negative definite), so standard errors do not exist."""


class ConvergenceError(TrustModelError):
    """Newton–Raphson did not meet its tolerances; `result` holds the last iterate."""

    def __init__(self, message: str, result: object | None = None) -> None:
        self.result = result
        super().__init__(message)


class NumericalError(TrustModelError, ArithmeticError):
    """An overflow or underflow that would have produced NaN or inf."""


class ConvergenceWarning(UserWarning):
    """Newton–Raphson did not converge and the caller asked for a warning, not an error."""


__all__ = [
    "ConvergenceError",
    "ConvergenceWarning",
    "DataError",
    "EmptyRiskSetError",
    "NotIdentifiableError",
    "NumericalError",
    "SeparationError",
    "SingularHessianError",
    "TrustModelError",
]
