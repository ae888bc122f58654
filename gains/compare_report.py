"""The thesis's chapter 6 claims, checked on a comparison's data: the key sentences of docs/results.md.

Each claim is a predicate on one scenario's cells; :func:`claims_markdown` says, for each, whether
the thesis's own Table 6.1 supports it (computed from ``THESIS_TABLE_6_1``, or "figures only" for
the effort claims, which the thesis makes from Figs. 6.5-6.8 without numbers) and in which of our
scenarios it holds.  Controllers with a failed run in a scenario count as "does not hold".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from gains.compare_tables import LABELS, THESIS_TABLE_6_1, Cell, scores

NN = ("abpsmc", "almsmc", "arbfsmc")  # the thesis's three network gains (offline)
THESIS_SET = ("smc", "abpsmc", "almsmc", "arbfsmc")


def _iae(cells: dict[str, Cell], c: str, axis: str) -> float | None:
    """Mean IAE; ∞ when the controller failed a run there (worse than anything); None if not flown."""
    cell = cells.get(c)
    if cell is None:
        return None
    return cell.axes[axis]["IAE"].mean if cell.complete else math.inf


def _thesis_iae(c: str, axis: str) -> float:
    return THESIS_TABLE_6_1[axis][c][0]


Getter = Callable[[str, str], "float | None"]


def _lower(get: Getter, a: str, b: str, axes: tuple[str, ...]) -> bool | None:
    vals = [(get(a, ax), get(b, ax)) for ax in axes]
    if any(x is None or y is None for x, y in vals):
        return None
    return all(x < y for x, y in vals)


def _lowest(get: Getter, c: str, among: tuple[str, ...], axes: tuple[str, ...]) -> bool | None:
    vals = {o: [get(o, ax) for ax in axes] for o in among}
    if any(v is None for vs in vals.values() for v in vs):
        return None
    return all(vals[c][i] <= min(v[i] for v in vals.values()) for i in range(len(axes)))


@dataclass(frozen=True)
class Claim:
    """text: the thesis's statement; where: its place; check(get) → True/False/None (not checkable)."""

    text: str
    where: str
    check: Callable[[Getter], bool | None]


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "ABPSMC, ALMSMC and ARBFSMC each have a lower x and y IAE than SMC",
        "Table 6.1, Figs. 6.1-6.2",
        lambda g: (
            None
            if any(_lower(g, c, "smc", ("x", "y")) is None for c in NN)
            else all(_lower(g, c, "smc", ("x", "y")) for c in NN)
        ),
    ),
    Claim(
        "ARBFSMC has the lowest x and y IAE of SMC, ABPSMC, ALMSMC, ARBFSMC",
        "Table 6.1, Ch. 6 text",
        lambda g: _lowest(g, "arbfsmc", THESIS_SET, ("x", "y")),
    ),
    Claim(
        "ALMSMC has a lower x and y IAE than ABPSMC",
        "Ch. 6 text",
        lambda g: _lower(g, "almsmc", "abpsmc", ("x", "y")),
    ),
    Claim(
        "ARBFSMC has the lowest z IAE of the four",
        "Table 6.1",
        lambda g: _lowest(g, "arbfsmc", THESIS_SET, ("z",)),
    ),
    Claim(
        "SMC has the lowest yaw IAE of the four",
        "Table 6.1",
        lambda g: _lowest(g, "smc", THESIS_SET, ("yaw",)),
    ),
)

EFFORT_CLAIM = "ABPSMC, ALMSMC and ARBFSMC each need less control effort (∫U²) and chatter less than SMC"


def _effort_holds(cells: dict[str, Cell]) -> bool | None:
    s = scores(cells)
    if any(c not in s for c in (*NN, "smc")):
        return None
    vals = [s[c][k] for c in NN for k in ("effort", "chattering")]
    if any(v != v for v in vals):  # NaN: a failed controller
        return False
    return all(v < 1.0 for v in vals)


def _verdict(where_yes: list[str], where_no: list[str], unknown: list[str]) -> str:
    n = len(where_yes) + len(where_no)
    if n == 0:
        return "not checkable here (controllers missing)"
    text = f"holds in {len(where_yes)} of {n} scenarios"
    if where_yes:
        text += f" ({', '.join(where_yes)})"
    if where_no:
        text += f"; not in {', '.join(where_no)}"
    if unknown:
        text += f"; not checkable in {', '.join(unknown)} (controllers not flown)"
    return text


def claim_results(agg: dict[str, dict[str, Cell]]) -> list[tuple[str, str, str, str]]:
    """(claim, where in the thesis, thesis's own numbers support it?, our verdict) per claim."""
    rows = []

    def thesis_get(c: str, ax: str) -> float | None:
        return _thesis_iae(c, ax)

    for cl in CLAIMS:
        th = cl.check(thesis_get)
        yes, no, unk = [], [], []
        for sc, cells in agg.items():
            r = cl.check(lambda c, ax, cells=cells: _iae(cells, c, ax))
            (unk if r is None else yes if r else no).append(sc)
        rows.append((cl.text, cl.where, "yes" if th else "no", _verdict(yes, no, unk)))
    yes, no, unk = [], [], []
    for sc, cells in agg.items():
        r = _effort_holds(cells)
        (unk if r is None else yes if r else no).append(sc)
    rows.append(
        (EFFORT_CLAIM, "Figs. 6.5-6.8, Ch. 6 summary", "figures only (no numbers)", _verdict(yes, no, unk))
    )
    return rows


def claims_markdown(agg: dict[str, dict[str, Cell]]) -> str:
    """The claims table (Markdown), with a line naming the controllers it is about."""
    rows = claim_results(agg)
    lines = [
        "| Thesis claim | Where | Thesis's Table 6.1 supports it | Here |",
        "|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    names = ", ".join(LABELS[c] for c in THESIS_SET)
    return (
        "\n".join(lines)
        + f"\n\nClaims compare the thesis's four controllers ({names}) by mean IAE over seeds; a controller"
        " with a failed run in a scenario makes the claim fail there. ASMC and ARBFSMC-online are extra"
        " controllers of this project and are not part of the claims.\n"
    )


def _count(winners: dict[str, str | None]) -> str:
    """ "SMC 8 (nominal, ...), ASMC 2 (...)" from scenario → winner."""
    by: dict[str, list[str]] = {}
    for sc, c in winners.items():
        by.setdefault(LABELS.get(c, c) if c else "none (all failed)", []).append(sc)
    ranked = sorted(by.items(), key=lambda kv: -len(kv[1]))
    return "; ".join(f"{name} in {len(scs)} ({', '.join(scs)})" for name, scs in ranked)


def findings_markdown(agg: dict[str, dict[str, Cell]], results: list) -> str:
    """The key sentences of the results page, written from the data (a bullet list)."""
    from gains.compare_tables import winners

    n = len(agg)
    lines = []
    for kind, what in (
        ("tracking", "Best tracking score (IAE over x, y, z, yaw)"),
        ("effort", "Lowest effort score (∫U² over U1..U4)"),
        ("chattering", "Lowest chattering score (Σ|ΔU| over U1..U4)"),
    ):
        lines.append(
            f"* {what}, of {n} scenarios: {_count({sc: winners(c)[kind] for sc, c in agg.items()})}."
        )
    adaptive = [
        c
        for c in ("asmc", "abpsmc", "almsmc", "arbfsmc", "arbfsmc-online")
        if any(c in v for v in agg.values())
    ]
    best = {}
    for sc, cells in agg.items():
        s = scores(cells)
        cand = {c: s[c]["tracking"] for c in adaptive if c in s and s[c]["tracking"] == s[c]["tracking"]}
        best[sc] = min(cand, key=cand.__getitem__) if cand else None
    if adaptive:
        lines.append(f"* Best tracking among the adaptive controllers (all but SMC): {_count(best)}.")
    for c in NN:
        below = [sc for sc, cells in agg.items() if c in cells and scores(cells)[c]["effort"] < 1.0]
        if any(c in cells for cells in agg.values()):
            lines.append(
                f"* {LABELS[c]} needs less effort than SMC (effort score < 1) in {len(below)} of {n} "
                "scenarios."
            )
    failed = [r for r in results if not r.ok]
    if failed:
        by: dict[tuple[str, str], list[str]] = {}
        for r in failed:
            by.setdefault((r.spec.scenario, LABELS.get(r.spec.controller, r.spec.controller)), []).append(
                str(r.spec.seed)
            )
        text = "; ".join(f"{c} in {sc} (seed {', '.join(s)})" for (sc, c), s in by.items())
        lines.append(f"* {len(failed)} of {len(results)} runs failed (diverged): {text}.")
    else:
        lines.append(f"* None of the {len(results)} runs failed.")
    return "\n".join(lines) + "\n"
