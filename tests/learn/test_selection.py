from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from ballu_rt.learn.features import DISSERTATION_DS, DISSERTATION_SS
from ballu_rt.learn.segmentation import segment
from ballu_rt.learn.selection import (
    SelectionConfig,
    bic,
    plot_scores,
    rank,
    rank_r2,
    search,
    select,
    spearman_matrix,
    spearman_with,
)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spearman_equals_scipy_with_ties(seed):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((200, 5))
    x[:, 1] = np.round(x[:, 1])            # many ties
    x[:, 2] = x[:, 0] ** 3 + 0.1 * x[:, 2]  # monotone relation
    y = np.exp(x[:, 0]) + 0.3 * rng.standard_normal(200)
    ours = spearman_matrix(x)
    ref = stats.spearmanr(x).statistic
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    for j in range(5):
        assert spearman_with(x, y)[j] == pytest.approx(stats.spearmanr(x[:, j], y).statistic, abs=1e-12)
    np.testing.assert_allclose(rank(x[:, 1]), stats.rankdata(x[:, 1]))


def test_constant_column_scores_nan_like_scipy():
    x = np.column_stack([np.arange(10.0), np.ones(10)])
    c = spearman_matrix(x)
    assert np.isnan(c[0, 1]) and np.isnan(c[1, 1])
    with np.errstate(all="ignore"), pytest.warns(stats.ConstantInputWarning):
        assert np.isnan(stats.spearmanr(x[:, 0], x[:, 1]).statistic)


def test_rank_r2_is_the_r2_of_least_squares_on_ranks():
    rng = np.random.default_rng(4)
    x = rng.standard_normal((400, 3))
    y = x[:, 0] ** 3 - 0.5 * x[:, 1] + 0.3 * rng.standard_normal(400)
    r = spearman_with(x, y)
    ours = rank_r2(r, spearman_matrix(x))
    a = np.column_stack([np.ones(400), rank(x)])
    ry = rank(y)
    resid = ry - a @ np.linalg.lstsq(a, ry, rcond=None)[0]
    assert ours == pytest.approx(1 - resid.var() / ry.var(), abs=1e-9)


def test_search_rejects_redundant_pairs_and_matches_brute_force():
    rng = np.random.default_rng(3)
    base = rng.standard_normal((300, 4))
    x = np.column_stack([base, base[:, 0] + 0.01 * rng.standard_normal(300)])  # feature 4 duplicates 0
    y = base[:, 0] + 0.6 * base[:, 1] + 0.3 * base[:, 2] + 0.5 * rng.standard_normal(300)
    r, corr = spearman_with(x, y), spearman_matrix(x)
    cfg = SelectionConfig(max_size=5, redundancy_max=0.8)
    combo, _r2, score, _ = search(r, corr, 300, cfg)
    assert not ({0, 4} <= set(combo))
    import itertools
    best = min((bic(rank_r2(r[list(c)], corr[np.ix_(c, c)]), len(c), 300), c)
               for k in range(1, 6) for c in itertools.combinations(range(5), k)
               if all(abs(corr[a, b]) <= 0.8 for a, b in itertools.combinations(c, 2)))
    assert score == pytest.approx(best[0])
    assert set(combo) == set(best[1])
    assert {1, 2} <= set(combo) and set(combo) & {0, 4}   # the three true inputs (one of the twins)
    assert 3 not in combo                                  # the irrelevant one pays ln n and stays out


def test_selection_finds_the_variables_the_durations_depend_on(synthetic, tmp_path):
    result = select(segment(synthetic))
    ds, ss = result["DS"], result["SS"]
    # synthetic DS durations depend on the entry height, SS durations on the entry speed
    assert any(f.startswith("p_cz[") or f.startswith("v_cz[") for f in ds.pool[:4])
    assert "p_cz" in ds.selected_variables or "p_cz-" in ds.selected_variables
    assert any(v.startswith("v_cx") or v in ("s", "p_FFx", "p_HFx") for v in ss.selected_variables)
    assert ds.scores == sorted(ds.scores, reverse=True)
    assert set(ds.dissertation_scores) == set(DISSERTATION_DS.names)
    assert set(ss.dissertation_scores) == set(DISSERTATION_SS.names)
    assert np.isfinite(ds.dissertation_objective)
    cmp = ss.comparison()
    assert set(cmp["common"]) | set(cmp["only_dissertation"]) == set(cmp["dissertation"])
    png = plot_scores(result, tmp_path / "fig4_2.png")
    assert png.stat().st_size > 10_000
