"""The paper's four testing cases and the agent policy each one runs (`pnav agent --policy`).

- SP: shortest path (the planner's theta 0), the default governors (schedutil, nvhost_podgov).
- SP+uDVFS: shortest path, utilisation-aware DVFS (one level up above 80 %, down below 30 %).
- pNav+uDVFS: pNav's parameters and power-aware planner, uDVFS's clocks.
- pNav: the coordinator decides clocks and parameters.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pnav.errors import PnavError


@dataclass(frozen=True)
class Case:
    name: str  # as the paper writes it
    policy: str  # the agent's --policy
    description: str

    @property
    def slug(self) -> str:
        """A file-name form of the name: SP+uDVFS -> sp-udvfs."""
        return re.sub(r"[^a-z0-9]+", "-", self.name.lower()).strip("-")


CASES: tuple[Case, ...] = (
    Case("SP", "default", "shortest path, default governors (schedutil, nvhost_podgov)"),
    Case("SP+uDVFS", "udvfs", "shortest path, utilisation-aware DVFS"),
    Case("pNav+uDVFS", "pnav+udvfs", "pNav's parameters and planner, uDVFS's clocks"),
    Case("pNav", "pnav", "pNav: the coordinator's clocks and parameters"),
)
DEFAULT_CASES = ",".join(case.name for case in CASES)


def case_named(name: str) -> Case:
    """The case of a name (SP, SP+uDVFS, pNav+uDVFS, pNav) or of its agent policy, in any letter case."""
    wanted = name.strip().lower()
    for case in CASES:
        if wanted in (case.name.lower(), case.policy):
            return case
    raise PnavError(
        f"unknown case {name!r}",
        f"use cases of {DEFAULT_CASES} (or their policies {', '.join(case.policy for case in CASES)})",
    )


def parse_cases(text: str) -> tuple[Case, ...]:
    """A comma-separated list of cases, each once, in the order given."""
    names = [part for part in text.split(",") if part.strip()]
    if not names:
        raise PnavError("--cases names no case", f"give a comma-separated list of {DEFAULT_CASES}")
    chosen: list[Case] = []
    for name in names:
        case = case_named(name)
        if case in chosen:
            raise PnavError(f"case {case.name} is given twice", "name each case once")
        chosen.append(case)
    return tuple(chosen)
