"""The one error type of the missions package.

`MissionError` is a `ValueError` whose text is one line, `<file>: <field.path>: <problem>`, e.g.
`ch3_square.yaml: reference.segments[2].duration: must be greater than 0, got -1`. The command line
turns it into `tiltrotor: error: ...` and exit code 2.
"""

from __future__ import annotations


class MissionError(ValueError):
    """A mission (or .plan) file that cannot be used.

    file: the file at fault; field: the dotted field path inside it ("" for the whole file);
    problem: what is wrong, in words.
    """

    def __init__(self, file: str, field: str, problem: str):
        self.file = str(file)
        self.field = field
        self.problem = " ".join(str(problem).split())  # always one line
        text = f"{self.file}: {self.field}: {self.problem}" if field else f"{self.file}: {self.problem}"
        super().__init__(text)


def join_path(*parts: str | int) -> str:
    """Dotted field path with list indices in brackets: ("reference", "segments", 2) -> reference.segments[2]."""
    text = ""
    for part in parts:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part != "":
            text += f".{part}" if text else str(part)
    return text
