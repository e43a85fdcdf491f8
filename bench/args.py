"""Comma-separated benchmark flags, read once: names from a known set, and frame losses.

Each returns the list or exits naming the flag and what is wrong with it.
"""

from __future__ import annotations


def names(text: str, known: tuple[str, ...], flag: str) -> list[str]:
    """The names in ``text``, each one of ``known``."""
    out = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in out if n not in known]
    if bad or not out:
        raise SystemExit(f"error: {flag}: {', '.join(bad) or 'none given'}; one of {known}")
    return out


def losses(text: str, flag: str) -> list[float]:
    """The frame losses in ``text``, each in [0, 1)."""
    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"error: {flag}: not a list of numbers: {text!r}") from None
    if not out or any(not 0.0 <= x < 1.0 for x in out):
        raise SystemExit(f"error: {flag}: each must be in [0, 1), got {text}")
    return out
