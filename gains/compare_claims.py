"""The thesis's chapter 6 claims, as paired comparisons that a suite's summary.json can decide.

Each claim is a list of comparisons (a, b, figure) — "controller a's figure is lower than b's" —
that must *all* hold.  The thesis suite decides a comparison by the paired interval over seeds
(``gains.compare_stats``); the fronts suite by whether a's front lies below b's at equal cost
(``gains.compare_fronts``).  Verdict of a claim (:func:`claim_verdict`):

* **holds** — every comparison is significantly in the claimed direction;
* **does not hold** — at least one comparison is significantly the other way (or the fronts cross);
* **not resolved** — no comparison against it, but some are ties (interval contains 0) or untested;
* **not checkable** — a controller is missing or failed every run.

The thesis's own support is computed from Table 6.1's IAE values (``THESIS_TABLE_6_1``), except for
the effort claim, which the thesis makes from Figs. 6.5-6.8 without numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

#: Table 6.1 of the thesis (chapter 6, "Comparison of SMC and NN-Based Controllers Using Error
#: Indices"): axis → controller → (IAE, ITAE, RMSE).  Source data, copied from the thesis.
THESIS_TABLE_6_1: dict[str, dict[str, tuple[float, float, float]]] = {
    "x": {
        "smc": (4.6284, 277.4674, 0.0577),
        "abpsmc": (1.5166, 89.4698, 0.0193),
        "almsmc": (1.3525, 80.2496, 0.0170),
        "arbfsmc": (1.2893, 53.1388, 0.0390),
    },
    "y": {
        "smc": (4.2920, 264.8235, 0.0552),
        "abpsmc": (1.8697, 117.0607, 0.0242),
        "almsmc": (1.7117, 107.8144, 0.0221),
        "arbfsmc": (0.7324, 38.6584, 0.0101),
    },
    "z": {
        "smc": (0.0315, 0.1138, 0.0015),
        "abpsmc": (0.0392, 0.1611, 0.0015),
        "almsmc": (0.4137, 10.7319, 0.0056),
        "arbfsmc": (0.0034, 0.0256, 0.0002),
    },
    "yaw": {
        "smc": (0.0025, 0.0518, 0.0002),
        "abpsmc": (0.1475, 2.2409, 0.0097),
        "almsmc": (0.1284, 2.0285, 0.0087),
        "arbfsmc": (0.1812, 2.3230, 0.0122),
    },
}
TABLE_METRICS: tuple[str, ...] = ("IAE", "ITAE", "RMSE")
NN: tuple[str, ...] = ("abpsmc", "almsmc", "arbfsmc")
LABELS = {
    "smc": "SMC",
    "asmc": "ASMC",
    "abpsmc": "ABPSMC",
    "almsmc": "ALMSMC",
    "arbfsmc": "ARBFSMC",
    "arbfsmc-online": "ARBFSMC-online",
    "stsmc": "STSMC",
    "se3": "SE(3)",
}


def thesis_ratio(axis: str, controller: str, metric: str = "IAE") -> float | None:
    """Table 6.1's figure of ``controller`` divided by SMC's (None if the table has no row)."""
    rows = THESIS_TABLE_6_1[axis]
    if controller not in rows:
        return None
    i = TABLE_METRICS.index(metric)
    return rows[controller][i] / rows["smc"][i]


Comparison = tuple[str, str, str]  # (a, b, figure): a's figure lower than b's


@dataclass(frozen=True)
class Claim:
    """key: short id; text: the thesis's statement; where: its place in the thesis; comparisons:
    all must hold; cost: the fronts suite's cost axis for it ("chattering", or "both" = at equal
    effort and at equal chattering)."""

    key: str
    text: str
    where: str
    comparisons: tuple[Comparison, ...]
    cost: str = "chattering"

    def header(self) -> dict[str, str]:
        """The claim's key, text, place and the thesis's own support (summary.json)."""
        return {
            "key": self.key,
            "text": self.text,
            "where": self.where,
            "thesis_table_6_1": self.thesis_support(),
        }

    def thesis_support(self) -> str:
        """ "yes" / "no" from Table 6.1's IAE values, or "figures only"."""
        vals = []
        for a, b, fig in self.comparisons:
            metric, _, axis = fig.partition(".")
            if metric not in TABLE_METRICS or axis not in THESIS_TABLE_6_1:
                return "figures only (no numbers)"
            vals.append(THESIS_TABLE_6_1[axis][a][0] < THESIS_TABLE_6_1[axis][b][0])
        return "yes" if all(vals) else "no"


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "nn-xy",
        "ABPSMC, ALMSMC and ARBFSMC each have a lower x and y IAE than SMC",
        "Table 6.1, Figs. 6.1-6.2",
        tuple((c, "smc", f"IAE.{ax}") for c in NN for ax in ("x", "y")),
    ),
    Claim(
        "rbf-best-xy",
        "ARBFSMC has the lowest x and y IAE of SMC, ABPSMC, ALMSMC, ARBFSMC",
        "Table 6.1, Ch. 6 text",
        tuple(("arbfsmc", c, f"IAE.{ax}") for c in ("smc", "abpsmc", "almsmc") for ax in ("x", "y")),
    ),
    Claim(
        "lm-over-bp-xy",
        "ALMSMC has a lower x and y IAE than ABPSMC",
        "Ch. 6 text",
        (("almsmc", "abpsmc", "IAE.x"), ("almsmc", "abpsmc", "IAE.y")),
    ),
    Claim(
        "rbf-best-z",
        "ARBFSMC has the lowest z IAE of the four",
        "Table 6.1",
        tuple(("arbfsmc", c, "IAE.z") for c in ("smc", "abpsmc", "almsmc")),
    ),
    Claim(
        "smc-best-yaw",
        "SMC has the lowest yaw IAE of the four",
        "Table 6.1",
        tuple(("smc", c, "IAE.yaw") for c in NN),
    ),
    Claim(
        "nn-effort",
        "ABPSMC, ALMSMC and ARBFSMC each need less control effort (∫U²) and chatter less than SMC",
        "Figs. 6.5-6.8, Ch. 6 summary",
        tuple((c, "smc", fig) for c in NN for fig in ("effort", "chattering")),
        cost="both",
    ),
)

HOLDS, FAILS, OPEN, NA = "holds", "does not hold", "not resolved", "not checkable"


def claim_verdict(verdicts: Iterable[str]) -> str:
    """One claim's verdict from its comparisons' verdicts ("lower", "higher", "crossing", "tie",
    "untested", "n/a"), by the rules of the module doc."""
    vs = list(verdicts)
    if not vs or "n/a" in vs:
        return NA
    if all(v == "lower" for v in vs):
        return HOLDS
    if any(v in ("higher", "crossing") for v in vs):
        return FAILS
    return OPEN


def decide(claim: Claim, compare: Callable[[str, str, str], str]) -> tuple[str, dict[str, int]]:
    """(verdict, counts of the comparisons' verdicts) with ``compare(a, b, figure) -> verdict``."""
    vs = [compare(a, b, fig) for a, b, fig in claim.comparisons]
    counts: dict[str, int] = {}
    for v in vs:
        counts[v] = counts.get(v, 0) + 1
    return claim_verdict(vs), counts


def counts_text(counts: dict[str, int]) -> str:
    """ "4 lower, 2 tie" in a fixed order."""
    order = ("lower", "tie", "untested", "higher", "crossing", "n/a")
    return ", ".join(f"{counts[k]} {k}" for k in order if counts.get(k))
