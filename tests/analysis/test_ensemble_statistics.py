"""The frictional criterion's statistics (benchmarks/cd.py): the two one-sided t tests that decide
whether the parallel solver's mean peak is the serial one's within 0.5°, and the merging of
saved per-test lines from several sittings into one ensemble."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cd():
    spec = importlib.util.spec_from_file_location("bench_cd", ROOT / "benchmarks" / "cd.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_equivalence_verdicts(cd):
    rng = np.random.default_rng(3)
    tight = 0.05 + 0.1 * rng.standard_normal(30)
    ci95, ci90, verdict = cd.equivalence(tight)
    assert verdict == "equivalent" and -0.5 < ci90[0] < ci90[1] < 0.5 and ci95[0] < ci90[0]
    assert cd.equivalence(2.0 + 0.1 * rng.standard_normal(6))[2] == "different"
    # the mean inside the margin but its interval past it: not decided either way
    wide = np.array([1.01, -1.45, 1.05, 1.27, -0.67, -0.68, 0.34, -0.45, -0.12, 1.69])
    ci95, ci90, verdict = cd.equivalence(wide)
    assert verdict == "undecided" and ci90[0] < -0.39 and ci90[1] > 0.78
    # the same scatter over four times the tests, centred: decided
    assert cd.equivalence(np.tile(wide - wide.mean(), 4))[2] == "equivalent"


def _line(material, seed, **kw):
    return json.dumps(
        {
            "engine": "cd",
            "material": material,
            "seed": seed,
            "serial_peak_deg": 30.0 + seed,
            "serial_late_mean_deg": 24.0,
            **kw,
        }
    )


def test_ensemble_of_merges_sittings_and_refuses_conflicts(cd, tmp_path, capsys):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    a.write_text(
        "\n".join(
            _line("polygons", s, threads_peak_deg=30.0 + s + 0.1 * s, threads_late_mean_deg=24.2, threads_wall_s=1.0)
            for s in (1, 2, 3)
        )
        + "\n"
    )
    b.write_text(
        "\n".join(
            _line(
                "polygons",
                s,
                serial_backward_peak_deg=30.0 + s - 0.2,
                serial_backward_late_mean_deg=23.9,
                threads_wall_s=2.0,
            )
            for s in (1, 2, 3)
        )
        + "\n"
    )
    assert cd.ensemble_of([str(a), str(b)]) == 0
    ens = json.loads(capsys.readouterr().out)
    assert ens["ensemble"] == "polygons" and ens["seeds"] == [1, 2, 3] and ens["n_tests"] == 3
    assert ens["threads_peak_difference_mean_deg"] == pytest.approx(0.2)
    assert ens["serial_backward_peak_difference_mean_deg"] == pytest.approx(-0.2)
    assert ens["serial_backward_peak_difference_sd_deg"] == pytest.approx(0.0)
    # a solver only some tests have is left out of the line
    c = tmp_path / "c.jsonl"
    c.write_text(_line("polygons", 4, threads_peak_deg=34.0, threads_late_mean_deg=24.0) + "\n")
    assert cd.ensemble_of([str(a), str(b), str(c)]) == 0
    ens = json.loads(capsys.readouterr().out)
    assert ens["n_tests"] == 4 and "threads_peak_difference_mean_deg" in ens
    assert "serial_backward_peak_difference_mean_deg" not in ens
    # the same test and solver measured twice, differently: an error naming it
    d = tmp_path / "d.jsonl"
    d.write_text(_line("polygons", 2, threads_peak_deg=99.0, threads_late_mean_deg=24.2) + "\n")
    with pytest.raises(SystemExit, match="polygons seed 2: threads_peak_deg = 99.0"):
        cd.ensemble_of([str(a), str(d)])


def test_saved_ensemble_lines_are_consistent(cd, capsys):
    """benchmarks/results/tab2_compare_kernels.jsonl: every test's lines agree (merge cleanly),
    and each material's ensemble covers its threads-kernel tests."""
    assert cd.ensemble_of([str(ROOT / "benchmarks" / "results" / "tab2_compare_kernels.jsonl")]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert {x["ensemble"] for x in lines} == {"disks", "polygons"}
    assert all(x["n_tests"] >= 5 and "threads_peak_within_0.5deg" in x for x in lines)
