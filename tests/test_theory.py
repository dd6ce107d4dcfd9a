"""The theorems checked numerically: design constants by hand, the minimax fit on known answers,
V1 along a run against its definition, Lemma 2 on a binomial design, validation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import fuzzydob
from fuzzydob import theory
from fuzzydob.front.cli import main


@pytest.mark.parametrize("example, c1, gamma, Gamma", [(1, 3.5, 1.5, 1.5), (2, 2.5, 1.5, 2.0)])
def test_the_design_constants_of_both_examples_by_hand(example, c1, gamma, Gamma):
    d = theory.design(fuzzydob.paper_example(example))
    lam = 1.0 / Gamma  # Gamma = Gamma I: every eigenvalue of Gamma^-1 is 1 / Gamma
    assert d["Gamma_inverse_eigenvalues"] == pytest.approx([lam] * 5)
    c0, c3 = c1 - 0.5 - 4 / gamma, 0.75 * c1 - 4 / gamma
    assert d["theorem1"]["c0"] == pytest.approx(c0) and d["theorem2"]["c3"] == pytest.approx(c3)
    assert d["theorem1"]["rho"] == pytest.approx(min(2 * c0, gamma / (2 * lam)))
    assert d["theorem2"]["rho"] == pytest.approx(min(2 * c3, gamma / (4 * lam)))
    assert d["theorem2"]["rho_sharp"] == pytest.approx(min(2 * c3, gamma / (2 * lam)))
    assert not d["conditions"]["c3_positive"]["holds"]  # 2.625 - 2.667 in Example 1; -0.79 in Example 2
    assert d["conditions"]["c0_positive"]["holds"] == (example == 1)  # c0 = 1/3 and -2/3
    assert d["c1_for_c3"] == pytest.approx(16 / 4.5)


def test_a_matrix_gamma_gives_its_inverse_eigenvalues():
    A = np.diag([1.0, 2.0, 4.0, 5.0, 10.0])
    loop = fuzzydob.paper_example(1)
    import dataclasses

    loop = dataclasses.replace(loop, controller=dataclasses.replace(loop.controller, Gamma=tuple(map(tuple, A))))
    d = theory.design(loop)
    assert d["Gamma_inverse_eigenvalues"] == pytest.approx([0.1, 0.2, 0.25, 0.5, 1.0])
    assert d["theorem2"]["rho_sharp"] == pytest.approx(min(2 * d["theorem2"]["c3"], 1.5 / 2))


def test_a_function_the_basis_represents_has_no_minimax_residual():
    rng = np.random.default_rng(0)
    basis = fuzzydob.FuzzyBasis()
    X = rng.uniform(-2, 2, size=(300, 3))
    Phi = np.array([basis.evaluate(x) for x in X])
    W = np.array([1.0, -2.0, 0.5, 3.0, -1.0])
    W_fit, eps0 = theory.minimax_fit(Phi @ W, Phi)
    assert eps0 < 1e-9 and np.allclose(W_fit, W, atol=1e-6)


def test_the_minimax_line_matches_a_brute_force_search():
    x = np.linspace(0.0, 2.0, 201)
    F = np.exp(x)
    Phi = np.column_stack([np.ones_like(x), x])
    (a, b), eps0 = theory.minimax_fit(F, Phi)
    # brute force over a fine grid of lines a + b x
    A, B = np.meshgrid(np.linspace(0.0, 2.0, 401), np.linspace(2.0, 4.0, 401), indexing="ij")
    err = np.max(np.abs(F[None, None, :] - A[..., None] - B[..., None] * x[None, None, :]), axis=2)
    assert eps0 <= err.min() + 1e-12  # the LP is at least as good as every grid line
    assert eps0 == pytest.approx(err.min(), abs=5e-3)  # and the grid comes close to it
    # Chebyshev: the error equioscillates at three points of [0, 2]
    r = F - a - b * x
    assert abs(r[0]) == pytest.approx(eps0, rel=1e-6) and abs(r[-1]) == pytest.approx(eps0, rel=1e-6)
    _, eps_ls = theory.least_squares_fit(F, Phi)
    assert eps_ls >= eps0


def test_v1_along_a_run_is_its_definition():
    loop = fuzzydob.paper_example(2, observer="set-invariance")
    r = fuzzydob.simulate(loop, t_final=2.0)
    W_star = np.linspace(-1, 1, 5)
    v = theory.V1(loop, r, W_star)
    for i in (0, 57, len(r.t) - 1):
        Wt = W_star - np.array([r[f"W{j + 1}"][i] for j in range(5)])
        assert v[i] == pytest.approx(0.5 * r["e_f"][i] ** 2 + 0.5 * Wt @ Wt / loop.controller.Gamma, rel=1e-14)


def test_lemma2_applies_to_a_binomial_filtered_error_only():
    ex1 = fuzzydob.paper_example(1)  # lambdas (1, 1.5): not (q^2, 2q)
    assert theory.binomial_q(ex1) is None and theory.lemma2_bounds(ex1, 1.0) is None
    import dataclasses

    binomial = dataclasses.replace(ex1, filtered_error=fuzzydob.FilteredError.from_q(1.5, 3))
    assert theory.binomial_q(binomial) == pytest.approx(1.5)
    assert theory.lemma2_bounds(binomial, 0.3) == pytest.approx([0.3 / 1.5**2, 2 * 0.3 / 1.5, 4 * 0.3])
    r = fuzzydob.simulate(binomial, t_final=20.0)
    doc = theory.check(binomial, r)
    lemma = doc["lemma2"]
    assert lemma["holds"] and all(e <= b for e, b in zip(lemma["e_max_after_transient"], lemma["bounds"]))


def test_the_check_of_a_design_that_meets_theorem_2(tmp_path):
    assert main(["theory", "--example", "1", "--observer", "set-invariance", "--set", "controller.c1=6",
                 "--set", "simulation.t_final=10", "--out", str(tmp_path / "T")]) == 0
    doc = json.loads((tmp_path / "T" / "theory.json").read_text())
    page = (tmp_path / "T" / "index.html").read_text()
    assert "c3_positive" in page and "sets.png" in page and (tmp_path / "T" / "sets.png").stat().st_size > 20_000
    assert doc["theorem"] == "theorem2" and doc["conditions"]["c3_positive"]["holds"]
    est = doc["estimated"]
    kappa = 0.75 * est["W_star_norm"] ** 2 + (2 * est["Delta"] / 5.5 + 3 * (est["eps_star"] + est["eps0_star"])) ** 2 / 6
    assert doc["kappa"] == pytest.approx(kappa)
    assert doc["kappa_over_rho"] == pytest.approx(kappa / doc["rho"])
    assert doc["p"] >= max(doc["observed"]["V1_0"], doc["kappa_over_rho"])
    assert doc["conditions"]["V1_stays_below_p"]["holds"]
    assert doc["observed"]["e_f_max"] <= doc["bounds"]["e_f"]  # (42) holds, with room to spare
    assert est["eps_star"] == pytest.approx(0.5, rel=1e-3)  # |0.5 cos^2| and |0.5 sin^3| of (44) peak at 0.5


def test_where_c3_fails_the_bounds_are_not_available():
    loop = fuzzydob.paper_example(1, observer="set-invariance")
    doc = theory.check(loop, fuzzydob.simulate(loop, t_final=3.0))
    assert doc["rho"] < 0 and doc["kappa_over_rho"] is None and doc["bounds"]["e_f"] is None
    assert not doc["conditions"]["rho_positive"]["holds"]


def test_region_and_p_are_validated():
    loop = fuzzydob.paper_example(2)
    r = fuzzydob.simulate(loop, t_final=1.0)
    with pytest.raises(ValueError, match="p: must be a finite number > 0"):
        theory.check(loop, r, p=-1.0)
    with pytest.raises(ValueError, match="region: need one"):
        theory.check(loop, r, region=[[0, 1]])
    with pytest.raises(ValueError, match="low < high"):
        theory.check(loop, r, region=[[0, 1], [1, 1]])
    assert main(["theory", "--example", "2", "--p", "0", "--out", "x"]) == 2
    assert math.isfinite(theory.check(loop, r, region=[[-1, 1], [-1, 1]])["estimated"]["Delta"])


def test_the_invariance_of_omega_1_is_checked_over_initial_states_inside_the_level_set():
    import dataclasses

    loop = fuzzydob.paper_example(1, observer="set-invariance")
    loop = dataclasses.replace(loop, controller=dataclasses.replace(loop.controller, c1=6.0))
    settings = fuzzydob.Settings(t_final=3.0)
    W_star = np.full(5, 2.0)
    quad = W_star @ W_star / loop.controller.Gamma
    p = quad / 2 + 0.5  # room for e_f(0)^2 < 1 only: the draws are rejected outside it
    inv = theory.invariance(loop, settings, W_star, p, [[-2, 2], [-2, 2], [-2, 2]], n_runs=6, workers=2)
    assert inv["runs"] == 6 and inv["tries"] > 6
    for row in inv["rows"]:
        assert theory.e_f0(loop, row["initial.x0"]) ** 2 < 1.0
        assert row["V1_0"] == pytest.approx(0.5 * theory.e_f0(loop, row["initial.x0"]) ** 2 + quad / 2)
        assert row["margin"] == pytest.approx(p - row["V1_max"]) and row["V1_max"] >= row["V1_0"] - 1e-12
    assert inv["fraction_invariant"] == sum(r["V1_max"] <= p for r in inv["rows"]) / 6
    none = theory.invariance(loop, settings, W_star, quad / 4, [[-2, 2]] * 3, n_runs=3)
    assert none["runs"] == 0 and "no initial state" in none["note"]


def test_remark7_puts_the_bound_beside_the_achieved_error_on_a_grid(tmp_path):
    assert main(["theory", "--example", "1", "--observer", "set-invariance", "--set", "controller.c1=6",
                 "--set", "simulation.t_final=6", "--vary", "controller.Gamma=1.5,6", "--workers", "2",
                 "--out", str(tmp_path / "R")]) == 0
    import pandas as pd

    t = pd.read_csv(tmp_path / "R" / "remark7.csv")
    assert list(t["controller.Gamma"]) == [1.5, 6.0]
    assert np.allclose(t["C"], np.sqrt(2 * t["kappa_over_rho"]))
    assert (t["e_f_max_late"] < t["C"]).all()
    # rho = min(2 c3, gamma Gamma / 4): Gamma = 6 lifts it from 0.5625 to 2 c3 = 3.667 ... capped by 2 c3
    assert t["rho"].tolist() == pytest.approx([1.5 * 1.5 / 4, min(2 * (0.75 * 6 - 4 / 1.5), 1.5 * 6 / 4)])
    assert "remark7.png" in (tmp_path / "R" / "index.html").read_text()


def test_a_region_given_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "G"
    assert main(["theory", "--example", "2", "--set", "simulation.t_final=3", "--region=-1:1,-2:2", "--out", str(out)]) == 0
    assert json.loads((out / "theory.json").read_text())["estimated"]["region"] == [[-1, 1], [-2, 2]]
    assert main(["theory", "--example", "2", "--region=-1:1", "--out", str(tmp_path / "bad")]) == 2
    assert "argument --region: need one [low, high] pair per state" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
