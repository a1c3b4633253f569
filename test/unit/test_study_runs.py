"""Sampling, per-sample replay and the chunk store (in process: Dask is the integration tests')."""
from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from dvsa_bringup.study import execute, runs, sampling, spec
from dvsa_bringup.study.cli import main
from test_study_spec import GOOD, write


@pytest.fixture
def study(tmp_path):
    return spec.load(write(tmp_path, GOOD.replace("parameters:\n", "parameters:\n  angle_noise: 1.0e-4\n")))


def test_each_sample_replays_alone_from_its_seed(study):
    whole = runs.run_chunk(study, 0, 0, 8)
    alone = runs.run_chunk(study, 0, 5, 6)
    for k in ("K0", "I_m", "angle_noise"):
        assert alone[k][0] == whole[k][5]  # inputs: the same draws, bit for bit
    # Metrics: a batch of 1 vs 8 differs only by the batched expm/Riccati rounding.
    for k in ("max_error", "rms_error", "energy"):
        assert alone[k][0] == pytest.approx(whole[k][5], rel=1e-9)


def test_sobol_design_has_n_times_d_plus_2_rows_within_bounds(tmp_path):
    s = spec.load(write(tmp_path, GOOD.replace("{type: montecarlo, samples: 8}", "{type: sobol, base_samples: 16}")))
    vals = sampling.values(s, 0, sampling.count(s))
    assert sampling.count(s) == 16 * 4 and len(vals["K0"]) == 64
    assert 0.9 <= vals["K0"].min() and vals["K0"].max() <= 1.1


def test_resume_finishes_with_every_row_once_and_the_same_values(study, tmp_path, capsys):
    args = ["--runs", str(tmp_path / "runs"), str(write(tmp_path, GOOD)), "--workers", "0", "--no-progress"]
    assert main(args) == 0
    [full] = list((tmp_path / "runs").glob("*_study_tiny"))
    reference = pq.read_table(full / "runs.parquet").to_pandas()
    chunk_files = sorted((full / "chunks").glob("*.parquet"))
    assert len(chunk_files) == 4  # 2 controllers x 8 samples / 4 per chunk
    for f in chunk_files[1::2]:  # as if killed with half the chunks written
        f.unlink()
    (full / "runs.parquet").unlink()
    assert main([*args, "--resume", str(full)]) == 0
    assert "resuming, 8 runs done" in capsys.readouterr().out
    resumed = pq.read_table(full / "runs.parquet").to_pandas()
    assert len(resumed) == 16 and not resumed.duplicated(["controller", "sample"]).any()
    assert resumed.equals(reference)
    assert {p.name for p in full.iterdir()} >= {"report.md", "summary.json", "distributions.png", "success_map.png"}


def test_a_changed_study_never_resumes_into_old_chunks(study, tmp_path):
    folder = tmp_path / "chunks"
    store = execute.ChunkStore(folder, study)
    c = execute.chunks(study)[0]
    store.write(c, runs.run_chunk(study, c.controller, c.start, c.stop))
    other = spec.load(write(tmp_path, GOOD.replace("seed: 3", "seed: 4")))
    with pytest.raises(spec.StudyError, match="chunks of another study"):
        execute.ChunkStore(folder, other)


def test_controllers_that_cannot_be_batched_run_scalar_in_the_same_study(tmp_path):
    s = spec.load(write(tmp_path, GOOD.replace("[lqr, ctc]", "[{name: lqr-under, kind: lqr, options: "
                                                           "{underactuated: true}}, lqr]")))
    scalar, batched = runs.run_chunk(s, 0, 0, 2), runs.run_chunk(s, 1, 0, 2)
    assert list(scalar["path"]) == ["scalar"] * 2 and list(batched["path"]) == ["batch"] * 2
    assert np.all(np.isnan(scalar["spectral_radius"])) and scalar["stable"].all()


def test_a_samples_noise_is_the_plant_sensors_stream_for_its_noise_seed(study):
    from dvsa_sim.plant import Sensor

    sched = runs._schedule(study)
    noise = sampling.noise(study, 3, 5, np.array([1e-4, 2e-4]), sched.steps)
    for j, i in enumerate((3, 4)):
        sensor = Sensor(0, [1e-4, 2e-4][j], sampling.noise_seed(study, i))
        got = np.array([sensor.measure([0.0, 0.0], k) for k in range(sched.steps + 1)])
        assert np.array_equal(got, noise[:, :, j])  # bit for bit: --verify replays it on the plant node


def test_verify_picks_stable_runs_in_turn_and_writes_each_nodes_model(study, tmp_path):
    import pandas as pd
    import yaml

    from dvsa_bringup.study import verify

    rows = [runs.run_chunk(study, c, 0, 8) for c in (0, 1)]
    df = pd.concat([pd.DataFrame(r) for r in rows], ignore_index=True)
    df.loc[(df["controller"] == "ctc") & (df["sample"] == 3), "stable"] = False
    pairs = verify.pick(study, df, 5)
    assert pairs == verify.pick(study, df, 5) and [c for c, _ in pairs] == [0, 1, 0, 1, 0]
    assert (1, 3) not in pairs and len(set(pairs)) == 5
    path = verify.parameter_file(study, 1, 4, tmp_path / "p.yaml")
    data = yaml.safe_load(path.read_text())
    vals = sampling.values(study, 4, 5)
    plant, model = data["/**/plant"]["ros__parameters"], data["/**/ctc_controller"]["ros__parameters"]
    assert plant["k0"] == study.plant.k0 and model["k0"] == study.plant.k0 * vals["K0"][0]
    assert plant["angle_noise"] == 1e-4 and plant["noise_seed"] == sampling.noise_seed(study, 4)
    with pytest.raises(spec.StudyError, match="--verify must be >= 0"):
        verify.check(study, -1)
    assert verify.unsupported(study) == []
