"""State selection of §4.2: Spearman scoring, DBSCAN tiers, multicollinearity filter, combination search.

1. *Scoring* (§4.2.2): for each phase type, the absolute Spearman correlation between every candidate
   feature (each Table 4.1 variable at the phase's entry and exit and at the entries of the two earlier
   phases, plus the two earlier durations) and the phase duration.
2. *Tiers* (§4.2.3, Fig. 4.2): DBSCAN groups the scores into levels, so no number of groups is chosen by
   hand; the candidate pool is expanded tier by tier from the best one.
3. *Multicollinearity*: the Spearman correlation between the pooled features; a combination holding two
   features correlated beyond ``redundancy_max`` is rejected.
4. *Combination search*: every admissible combination of the pool up to ``max_size`` is scored by how much
   of the duration's rank variance it explains together — the multiple correlation of ranks,
   R²(S) = r_Sᵀ C_S⁻¹ r_S from the Spearman vector r (features vs duration) and matrix C (between features) —
   and the size is chosen by the Bayesian information criterion n·ln(1 − R²) + |S|·ln n: "the largest
   correlation with the target and the least correlation between the variables", since a feature correlated
   with those already chosen adds little R² but always pays its ln n.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ballu_rt.learn.features import (
    DISSERTATION_DS,
    DISSERTATION_SS,
    DISSERTATION_VARIABLES,
    PHASES,
    Feature,
    StateDefinition,
    candidate_features,
    variable_label,
)
from ballu_rt.learn.segmentation import PhaseTable

NOT_CANDIDATES = {"p_cx": "world position: a duration model must not depend on where the robot is"}
"""Variables left out of the candidate list, with why."""
# -- Spearman (§1.3.1): Pearson correlation of ranks, ties get their average rank ---------------------------
def rank(values: np.ndarray) -> np.ndarray:
    """Average ranks (1-based) of each column of ``values`` (1-D or 2-D), ties sharing their mean rank."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1:
        return _rank1(arr)
    return np.column_stack([_rank1(arr[:, j]) for j in range(arr.shape[1])])


def _rank1(a: np.ndarray) -> np.ndarray:
    order = np.argsort(a, kind="mergesort")
    inv = np.empty_like(order)
    inv[order] = np.arange(order.size)
    s = a[order]
    first = np.r_[True, s[1:] != s[:-1]]
    dense = np.cumsum(first)[inv]
    bounds = np.r_[np.flatnonzero(first), a.size]
    return 0.5 * (bounds[dense] + bounds[dense - 1] + 1)


def spearman_matrix(x: np.ndarray) -> np.ndarray:
    """Spearman correlation between the columns of ``x`` (n, k): (k, k); NaN where a column is constant."""
    r = rank(x)
    r = r - r.mean(axis=0)
    norm = np.sqrt((r * r).sum(axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (r.T @ r) / np.outer(norm, norm)
    c[:, norm == 0] = np.nan
    c[norm == 0, :] = np.nan
    return np.clip(c, -1.0, 1.0)


def spearman_with(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman correlation of each column of ``x`` (n, k) with ``y`` (n,): (k,); NaN for constant columns."""
    return spearman_matrix(np.column_stack([x, y]))[:-1, -1]


# -- configuration and result --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SelectionConfig:
    score_min: float = 0.1        # step 1: features scoring below are not candidates at all
    tier_eps: float = 0.02        # DBSCAN radius on the score axis
    tier_min_samples: int = 2     # DBSCAN core size; a lone score becomes its own tier
    pool_min: int = 12            # expand tiers until the pool holds at least this many features ...
    pool_max: int = 18            # ... but never more than this (the best-scored ones of the last tier)
    max_size: int = 8             # largest combination searched
    redundancy_max: float = 0.9   # two features correlated beyond this never appear together
    extend: bool = True           # after the pool search, add lower-tier features ...
    min_r2_gain: float = 0.01     # ... each explaining at least this much more of the rank variance ...
    max_features: int = 10        # ... up to this many features in all (a compact state, §4.2)


@dataclass
class PhaseSelection:
    phase: str
    n_phases: int
    features: list[str]           # every candidate, sorted by score (descending)
    scores: list[float]
    signed: list[float]           # the signed Spearman coefficient behind each score
    tiers: list[int]              # DBSCAN tier of each candidate (0 = best tier), -1 below score_min
    pool: list[str]
    selected: list[str]
    objective: float              # rank R² of the selected combination
    n_combinations: int
    dissertation_objective: float  # rank R² of the dissertation's state definition on the same data
    dissertation_scores: dict[str, float] = field(default_factory=dict)

    @property
    def definition(self) -> StateDefinition:
        return StateDefinition.from_names(self.phase, self.selected)

    @property
    def selected_variables(self) -> list[str]:
        seen: dict[str, None] = {}
        for name in self.selected:
            seen.setdefault(variable_label(Feature.parse(name), self.phase), None)
        return list(seen)

    def comparison(self) -> dict:
        ours, theirs = set(self.selected_variables), set(DISSERTATION_VARIABLES[self.phase])
        return {"ours": self.selected_variables, "dissertation": DISSERTATION_VARIABLES[self.phase],
                "common": sorted(ours & theirs), "only_ours": sorted(ours - theirs),
                "only_dissertation": sorted(theirs - ours)}

    def to_json(self) -> dict:
        out = asdict(self)
        out["selected_variables"] = self.selected_variables
        out["comparison"] = self.comparison()
        return out


# -- the procedure -------------------------------------------------------------------------------------------
def score_tiers(scores: np.ndarray, cfg: SelectionConfig) -> np.ndarray:
    """DBSCAN on the 1-D score axis; tiers renumbered so 0 holds the best score; noise points get own
    tiers."""
    from sklearn.cluster import DBSCAN

    labels = DBSCAN(eps=cfg.tier_eps, min_samples=cfg.tier_min_samples).fit_predict(scores.reshape(-1, 1))
    nxt = labels.max() + 1
    for i in np.flatnonzero(labels < 0):
        labels[i], nxt = nxt, nxt + 1
    best = {lab: scores[labels == lab].max() for lab in np.unique(labels)}
    order = sorted(best, key=lambda lab: -best[lab])
    remap = {lab: k for k, lab in enumerate(order)}
    return np.array([remap[lab] for lab in labels], dtype=int)


def rank_r2(r: np.ndarray, corr: np.ndarray) -> float:
    """R² of the duration's ranks on the features' ranks (linear), from Spearman correlations alone."""
    c = np.nan_to_num(corr, nan=0.0)
    np.fill_diagonal(c, 1.0)
    try:
        return float(np.clip(r @ np.linalg.solve(c, r), 0.0, 1.0))
    except np.linalg.LinAlgError:
        return float(np.clip(r @ np.linalg.lstsq(c, r, rcond=None)[0], 0.0, 1.0))


def bic(r2: float, size: int, n: int) -> float:
    """Bayesian information criterion of a linear rank model with ``size`` inputs on ``n`` phases."""
    return n * float(np.log(max(1.0 - r2, 1e-12))) + size * float(np.log(n))


def search(r: np.ndarray, corr: np.ndarray, n: int, cfg: SelectionConfig
           ) -> tuple[tuple[int, ...], float, float, int]:
    """Best admissible combination of the pool: (indices, its rank R², its BIC, combinations scored).

    Depth-first over combinations in index order; a branch only grows by features compatible (|ρ| within
    ``redundancy_max``) with every member, so rejected pairs prune whole subtrees.
    """
    k = r.size
    c = np.nan_to_num(corr, nan=0.0)
    np.fill_diagonal(c, 1.0)
    compatible = np.abs(c) <= cfg.redundancy_max
    r = np.nan_to_num(r, nan=0.0)
    best: list = [(), 0.0, np.inf, 0]

    def grow(members: list[int], allowed: np.ndarray) -> None:
        for nxt in np.flatnonzero(allowed):
            combo = [*members, int(nxt)]
            idx = np.array(combo)
            r2 = rank_r2(r[idx], c[np.ix_(idx, idx)])
            score = bic(r2, len(combo), n)
            best[3] += 1
            if score < best[2]:
                best[0], best[1], best[2] = tuple(combo), r2, score
            if len(combo) < cfg.max_size:
                later = allowed.copy()
                later[: nxt + 1] = False
                grow(combo, later & compatible[nxt])

    grow([], np.ones(k, dtype=bool))
    return best[0], best[1], best[2], best[3]


def extend_forward(chosen: list[int], others: list[int], signed: np.ndarray, x: np.ndarray, n: int,
                   cfg: SelectionConfig, r2: float, score: float) -> tuple[list[int], float, float]:
    """Forward steps from the pool's best combination over every relevant feature: add the one that lowers
    the BIC most (and is not redundant with a chosen one) while it adds at least ``min_r2_gain`` of rank R²,
    up to ``max_features``. Catches features that score low alone but explain what the chosen ones leave
    (e.g. an exit value beside its entry value)."""
    chosen = list(chosen)
    while len(chosen) < cfg.max_features:
        best = None
        for k in others:
            if k in chosen:
                continue
            idx = [*chosen, k]
            c = spearman_matrix(x[:, idx])
            if np.any(np.abs(np.nan_to_num(c[-1, :-1])) > cfg.redundancy_max):
                continue
            cand_r2 = rank_r2(np.nan_to_num(signed[idx]), c)
            cand = bic(cand_r2, len(idx), n)
            if cand < score and cand_r2 - r2 >= cfg.min_r2_gain and (best is None or cand < best[2]):
                best = (k, cand_r2, cand)
        if best is None:
            break
        chosen.append(best[0])
        r2, score = best[1], best[2]
    return chosen, r2, score


def select_phase(table: PhaseTable, phase: str, cfg: SelectionConfig | None = None) -> PhaseSelection:
    cfg = cfg or SelectionConfig()
    variables = [v for v in table.dataset.variables if v not in NOT_CANDIDATES]
    cands = candidate_features(variables)
    x, y, rows = table.matrix(cands, phase)
    signed = spearman_with(x, y)
    scores = np.nan_to_num(np.abs(signed), nan=0.0)
    order = np.argsort(-scores, kind="stable")
    cands = [cands[i] for i in order]
    x, scores, signed = x[:, order], scores[order], signed[order]

    relevant = np.flatnonzero(scores >= cfg.score_min)
    if relevant.size == 0:
        from ballu_rt.learn.dataset import DatasetError
        raise DatasetError(f"{phase}: no feature reaches a Spearman score of {cfg.score_min} "
                           f"(best {scores[0]:.3f}); is the phase duration varied in the data?")
    tiers = np.full(scores.size, -1)
    tiers[relevant] = score_tiers(scores[relevant], cfg)
    pool: list[int] = []
    for tier in range(int(tiers.max()) + 1):
        pool += [int(i) for i in np.flatnonzero(tiers == tier)]
        if len(pool) >= cfg.pool_min:
            break
    pool = sorted(pool, key=lambda i: -scores[i])[: cfg.pool_max]
    corr = spearman_matrix(x[:, pool])
    combo, j, score, n = search(signed[pool], corr, rows.size, cfg)
    chosen = [pool[i] for i in combo]
    if cfg.extend:
        chosen, j, score = extend_forward(chosen, [int(i) for i in relevant if i not in chosen], signed,
                                          x, rows.size, cfg, j, score)
    selected = [cands[i].name for i in chosen]

    reference = DISSERTATION_SS if phase == "SS" else DISSERTATION_DS
    name_to_i = {f.name: i for i, f in enumerate(cands)}
    ref_idx = [name_to_i[n_] for n_ in reference.names if n_ in name_to_i]
    ref_j = (rank_r2(np.nan_to_num(signed[ref_idx]), spearman_matrix(x[:, ref_idx])) if ref_idx
             else float("nan"))
    return PhaseSelection(
        phase=phase, n_phases=int(rows.size), features=[f.name for f in cands],
        scores=[round(float(s), 6) for s in scores],
        signed=[round(float(s), 6) for s in np.nan_to_num(signed)],
        tiers=[int(t) for t in tiers], pool=[cands[i].name for i in pool], selected=selected,
        objective=round(j, 6), n_combinations=n, dissertation_objective=round(ref_j, 6),
        dissertation_scores={n_: round(float(scores[name_to_i[n_]]), 6) for n_ in reference.names
                             if n_ in name_to_i})


def select(table: PhaseTable, cfg: SelectionConfig | None = None) -> dict[str, PhaseSelection]:
    """§4.2 for both phases: {'DS': ..., 'SS': ...}."""
    return {phase: select_phase(table, phase, cfg) for phase in PHASES}


def plot_scores(result: dict[str, PhaseSelection], path: str | Path, top: int = 60) -> Path:
    """Fig. 4.2: the sorted scores of each phase, coloured by DBSCAN tier, selected features outlined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(result), 1, figsize=(12, 3.6 * len(result)), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for ax, (phase, sel) in zip(axes[:, 0], result.items(), strict=True):
        n = min(top, len(sel.scores))
        colors = [cmap(t % 10) if t >= 0 else (0.75, 0.75, 0.75, 1.0) for t in sel.tiers[:n]]
        bars = ax.bar(np.arange(n), sel.scores[:n], color=colors)
        for i in range(n):
            if sel.features[i] in sel.selected:
                bars[i].set_edgecolor("black")
                bars[i].set_linewidth(2.0)
        ax.set_xticks(np.arange(n))
        ax.set_xticklabels(sel.features[:n], rotation=90, fontsize=6)
        ax.set_ylabel("|Spearman ρ| with t_" + phase)
        ax.set_title(f"{phase}: {sel.n_phases} phases; selected (outlined): {', '.join(sel.selected)}",
                     fontsize=9)
        ax.set_ylim(0, 1)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(result: dict[str, PhaseSelection]) -> str:
    lines = ["| phase | selected features | mean score | state vector x (ours) | dissertation's x | "
             "rank R² ours | rank R² dissertation's |", "|---|---|---|---|---|---|---|"]
    for phase, sel in result.items():
        score = {f: s for f, s in zip(sel.features, sel.scores, strict=True)}
        feats = ", ".join(f"{f} ({score[f]:.2f})" for f in sel.selected)
        lines.append(f"| {phase} | {feats} | {np.mean([score[f] for f in sel.selected]):.3f} | "
                     f"{', '.join(sel.selected_variables)} | {', '.join(DISSERTATION_VARIABLES[phase])} | "
                     f"{sel.objective:.3f} | {sel.dissertation_objective:.3f} |")
    return "\n".join(lines)
