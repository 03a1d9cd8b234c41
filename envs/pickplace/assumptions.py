"""The demonstrated pick-and-place policy replayed in C MuJoCo under each assumption switch
(``docs/physics.md``)::

    python -m pi2jax_envs.pickplace.assumptions

prints, up and down, the total cost (Eq. 26), the terminal cost and whether the tube was
placed, as a Markdown table.
"""

from __future__ import annotations

import argparse

from .env import make

__all__ = ["ASSUMPTIONS", "assumption_table"]

ASSUMPTIONS = {  # table row -> env switches
    "defaults (no reach limit, no (g - x0))": {},
    "reach limit [1.01, 2.01] m": {"reach_limit": True},
    "with the (g - x0) factor of Eq. 2": {"dmp_scaling": "amplitude"},
    "the WAM arm carries the hand (env.arm=wam)": {"arm": "wam"},
}


def assumption_table() -> str:
    """The demonstrated (initial) policy replayed in C MuJoCo (``task.native_replay``), up
    and down, under each of the pick-and-place assumption switches (a Markdown table)."""
    rows = ["| | up: total (terminal, placed) | down: total (terminal, placed) |", "|---|---|---|"]
    for label, switches in ASSUMPTIONS.items():
        cells = []
        for direction in ("up", "down"):
            task = make({"direction": direction, **switches})
            r = task.native_replay(task.initial_policy())
            cells.append(f"{r['cost_total']:.3f} ({r['terminal']:.3f}, {'placed' if r['placed'] else 'not placed'})")
        rows.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return "\n".join(rows)


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    print(assumption_table())


if __name__ == "__main__":
    main()
