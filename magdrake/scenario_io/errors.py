"""The scenario loader's error and its one-line messages."""
from __future__ import annotations

#: Problems listed in one message (the rest are counted).
MAX_LISTED_PROBLEMS = 20


class ScenarioError(ValueError):
    """A scenario file or override is invalid.  The message names file, field and expectation."""


def short_text(text, n: int = 80) -> str:
    """``text`` cut to ``n`` characters for a message, with its length when cut."""
    text = str(text)
    return text if len(text) <= n else f"{text[:n]}... ({len(text)} characters)"


def one_line(exc) -> str:
    """An exception's message on one line (PyYAML's span several, with a context snippet)."""
    return short_text(" ".join(str(exc).split()), 400)


def format_problems(label: str, errors: list[str]) -> str:
    """One line for one problem; else a count and one line per problem (at most MAX_LISTED_PROBLEMS)."""
    if len(errors) == 1:
        return f"{label}: {errors[0]}"
    head = f"{label}: {len(errors)} problems in the scenario:"
    shown = errors[:MAX_LISTED_PROBLEMS]
    more = len(errors) - len(shown)
    return head + "".join(f"\n  - {e}" for e in shown) + (f"\n  - ... and {more} more" if more else "")
