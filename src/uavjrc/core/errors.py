"""Exceptions that the command line turns into one-line messages."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a file, a field and what is wrong with it.

    Parameters
    ----------
    problem : str
        What is wrong, phrased so that the user knows what to change.
    source : str, optional
        The file (or ``--set``, ``--option``) the input came from.
    field : str, optional
        The field inside the source, e.g. ``params.p_total_w`` or ``targets[2].x``.
    """

    def __init__(self, problem: str, source: str | None = None, field: str | None = None):
        self.problem = problem
        self.source = source
        self.field = field
        super().__init__(self.one_line())

    def with_source(self, source: str) -> InputError:
        """Return a copy that names ``source`` unless a source is already set."""
        return InputError(self.problem, self.source or source, self.field)

    def one_line(self) -> str:
        """The message as ``source: field: problem`` on a single line."""
        parts = [p for p in (self.source, self.field) if p]
        text = ": ".join([*parts, self.problem])
        return " ".join(text.split())
