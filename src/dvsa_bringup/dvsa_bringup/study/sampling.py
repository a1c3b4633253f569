"""The samples of a study: the design matrix and each sample's own random streams.

Sample ``i`` draws from ``SeedSequence(seed, spawn_key=(i, 0))`` (its Monte Carlo inputs), and
its sensor noise is the plant node's own stream for ``noise_seed`` = :func:`noise_seed` (drawn
from ``(i, 1)``), so any one sample replays alone from ``(seed, i)``, whatever the chunking (as
Drake's MonteCarloSimulation keeps each sample's generator), and on the ROS graph too
(``dvsa study --verify``). Sobol' designs come
from SALib (Saltelli's scheme, N (D + 2) rows without second order); grids are the product of
two ``linspace``.
"""
from __future__ import annotations

import numpy as np

from .spec import Distribution, Study


def rng(study: Study, index: int, stream: int) -> np.random.Generator:
    """Sample ``index``'s generator: stream 0 its inputs (stream 1 gives its noise seed)."""
    return np.random.default_rng(np.random.SeedSequence(study.seed, spawn_key=(int(index), stream)))


def noise_seed(study: Study, index: int) -> int:
    """Sample ``index``'s sensor noise seed: the plant node's ``noise_seed`` parameter that replays it."""
    return int(np.random.SeedSequence(study.seed, spawn_key=(int(index), 1)).generate_state(1)[0])


def _draw(d: Distribution, g: np.random.Generator) -> float:
    if d.kind == "uniform":
        return float(g.uniform(d.a, d.b))
    if d.kind == "normal":
        return float(g.normal(d.a, d.b))
    if d.kind == "lognormal":
        return float(d.a * np.exp(d.b * g.standard_normal()))
    return d.a


def problem(study: Study) -> dict:
    """SALib's problem dict over the varied parameters (bounds as SALib reads each distribution)."""
    dists, bounds = [], []
    for name in study.varied:
        d = study.parameters[name]
        if d.kind == "uniform":
            dists.append("unif"), bounds.append([d.a, d.b])
        elif d.kind == "normal":
            dists.append("norm"), bounds.append([d.a, d.b])
        else:  # SALib's lognorm: ln-space mean and standard deviation
            dists.append("lognorm"), bounds.append([float(np.log(d.a)), d.b])
    return {"num_vars": len(study.varied), "names": list(study.varied), "bounds": bounds, "dists": dists}


def count(study: Study) -> int:
    """Number of samples (runs per controller)."""
    if study.design in ("montecarlo", "line"):
        return study.size
    if study.design == "sobol":
        return study.size * (len(study.varied) + 2)
    return study.size**2


_MATRICES: dict[str, np.ndarray] = {}


def _matrix(study: Study) -> np.ndarray:
    key = study.digest()
    if key not in _MATRICES:  # per process: a worker builds it once for all its chunks
        _MATRICES[key] = _build_matrix(study)
    return _MATRICES[key]


def _build_matrix(study: Study) -> np.ndarray:
    if study.design == "line":  # internal (summary's one-at-a-time sweeps): one uniform range
        d = study.parameters[study.varied[0]]
        return np.linspace(d.a, d.b, study.size)[:, None]
    if study.design == "sobol":
        from SALib.sample import sobol

        return sobol.sample(problem(study), study.size, calc_second_order=False, scramble=True, seed=study.seed)
    if study.design == "grid":
        a, b = (study.parameters[n] for n in study.varied)
        ga, gb = np.meshgrid(np.linspace(a.a, a.b, study.size), np.linspace(b.a, b.b, study.size), indexing="ij")
        return np.column_stack([ga.ravel(), gb.ravel()])
    raise ValueError("montecarlo samples are drawn per sample, not from a matrix")


def span(d: Distribution) -> tuple[float, float]:
    """The range a distribution covers: uniform's bounds, else its 0.5 and 99.5 % quantiles."""
    if d.kind == "uniform":
        return d.a, d.b
    z = 2.5758  # standard normal 99.5 % quantile
    if d.kind == "normal":
        return d.a - z * d.b, d.a + z * d.b
    if d.kind == "lognormal":
        return d.a * float(np.exp(-z * d.b)), d.a * float(np.exp(z * d.b))
    return d.a, d.a


def values(study: Study, start: int, stop: int) -> dict[str, np.ndarray]:
    """Every parameter's value for samples ``start..stop-1`` (fixed ones repeated)."""
    n = stop - start
    out = {name: np.full(n, d.a) for name, d in study.parameters.items()}
    if study.design == "montecarlo":
        for j, i in enumerate(range(start, stop)):
            g = rng(study, i, 0)
            for name in study.varied:  # declared order: a sample's draws never depend on other samples
                out[name][j] = _draw(study.parameters[name], g)
    else:
        m = _matrix(study)[start:stop]
        for col, name in enumerate(study.varied):
            out[name] = m[:, col].copy()
    if "encoder_counts" in out:
        out["encoder_counts"] = np.round(out["encoder_counts"])
    return out


def noise(study: Study, start: int, stop: int, sigma: np.ndarray, steps: int) -> np.ndarray | None:
    """Angle noise (steps+1, 2, S) [rad] of std ``sigma``: per sample the draws the plant node's
    ``dvsa_sim.plant.Sensor`` makes with ``noise_seed`` (two a step, from step 0), bit for bit."""
    if not np.any(sigma > 0):
        return None
    out = np.zeros((stop - start, steps + 1, 2))  # a sample's draws contiguous: 5x faster to fill
    for j, i in enumerate(range(start, stop)):
        if sigma[j] > 0:
            out[j] = np.random.default_rng(noise_seed(study, i)).normal(0.0, sigma[j], (steps + 1, 2))
    return out.transpose(1, 2, 0)
