"""The plot panel's added signals over real HTTP (issue 27): a run's recorded speed in
`/signals` (null for a run without one, and for a stranger's `/sim/speed` of the wrong shape,
dtype, units or values: 200, never 500), and the two compared models' disagreement at every
frame in `/scores`, the very numbers Compare ranks (`multinet.predict.disagreement`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import h5py
import numpy as np
import pytest

from multinet.predict import disagreement
from tests.integration.conftest import (
    N_FRAMES,
    Server,
    start_server,
    stop_server,
    write_model,
    write_run,
)
from viewer.schemas import ScoresPublic, SignalsPublic

SPEED = np.linspace(0.0, 2.9, N_FRAMES).astype(np.float32)  # m/s, one row per frame


def _speed(data: object, **attrs: object) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        ds = f.create_dataset("sim/speed", data=data)
        for k, v in attrs.items():
            ds.attrs[k] = v
    return edit


def _sim_is_a_dataset(f: h5py.File) -> None:
    f.create_dataset("sim", data=np.zeros(3))  # "sim/speed" then leads through a dataset


RUNS: dict[str, Callable[[h5py.File], None] | None] = {  # run -> how its speed is stored
    "sim": _speed(SPEED, units="m/s"),
    "no_units": _speed(SPEED),  # the units attribute is optional: m/s is the format's
    "no_speed": None,  # an imported or real run
    "too_long": _speed(np.ones(N_FRAMES + 3, np.float32), units="m/s"),
    "two_columns": _speed(np.ones((N_FRAMES, 2), np.float32), units="m/s"),
    "scalar": _speed(np.float32(1.0), units="m/s"),
    "text": _speed(np.array([b"fast"] * N_FRAMES), units="m/s"),
    "booleans": _speed(np.ones(N_FRAMES, bool), units="m/s"),
    "not_finite": _speed(np.where(np.arange(N_FRAMES) == 7, np.nan, 1.0), units="m/s"),
    "km_per_hour": _speed(SPEED * 3.6, units="km/h"),
    "sim_dataset": _sim_is_a_dataset,
    "declared_huge": lambda f: f.create_dataset("sim/speed", shape=(10**10,), dtype="f4",
                                                chunks=(4096,)),  # 40 GB declared, never read
}
HOSTILE = [name for name in RUNS if name not in ("sim", "no_units", "no_speed")]


@pytest.fixture(scope="module")
def signals_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("plot-signals")
    for sub in ("runs", "models", "results", "recordings"):
        (root / sub).mkdir()
    for name, edit in RUNS.items():
        path = write_run(root / "runs" / f"{name}.h5")
        if edit is not None:
            with h5py.File(path, "r+") as f:
                edit(f)
    write_model(root / "models")
    write_model(root / "models", "mtl_test", kind="mtl")
    s = start_server(root, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


def _signals(server: Server, run: str) -> dict:
    with server.client() as c:
        r = c.get(f"/api/v1/runs/{run}/signals")
    assert r.status_code == 200, (run, r.status_code, r.text)
    return SignalsPublic.model_validate(r.json()).model_dump()  # as the OpenAPI spec says


def test_a_simulated_run_s_speed_is_served_per_frame_in_m_per_s(signals_server: Server) -> None:
    for run in ("sim", "no_units"):
        speed = _signals(signals_server, run)["speed"]
        assert len(speed) == N_FRAMES
        np.testing.assert_allclose(speed, SPEED, rtol=1e-6)


@pytest.mark.parametrize("run", ["no_speed", *HOSTILE])
def test_no_usable_speed_is_null_and_the_signals_still_200(signals_server: Server,
                                                           run: str) -> None:
    body = _signals(signals_server, run)
    assert body["speed"] is None
    assert len(body["steer"]) == N_FRAMES  # the rest of the answer is whole


def test_scores_carry_the_disagreement_at_every_frame_compare_ranks(
        signals_server: Server) -> None:
    models = ["multinet_test", "mtl_test"]
    with signals_server.client() as c:
        values = {}
        for m in models:
            values[m] = _ready(c, f"/api/v1/runs/sim/predictions?model={m}")["values"]
        scores = _ready(c, f"/api/v1/runs/sim/scores?models={','.join(models)}&split=all")
        single = _ready(c, "/api/v1/runs/sim/scores?models=multinet_test&split=all")
    ScoresPublic.model_validate(scores)  # the answer is what the OpenAPI spec says
    d = scores["disagreement"]
    assert d["models"] == models and len(d["values"]) == N_FRAMES
    core = disagreement(np.array(values[models[0]]), np.array(values[models[1]]))  # (N,)
    assert core.max() > 0  # two different networks: the check below could fail
    np.testing.assert_allclose(d["values"], core, rtol=1e-4, atol=1e-9)
    for top in d["top"]:  # Compare's ranking is of these very numbers
        assert top["score"] == pytest.approx(d["values"][top["frame"]], rel=1e-5)
    assert single["disagreement"] is None


def _ready(client, path: str, timeout: float = 300) -> dict:  # noqa: ANN001 - httpx.Client
    """GET `path` until the server has computed it (202 with progress until then); the
    deadline only keeps a hang from lasting forever."""
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(path)
        if r.status_code == 200:
            return r.json()
        assert r.status_code == 202, (path, r.status_code, r.text)
        assert time.monotonic() < deadline, f"{path} still computing: {r.text}"
        time.sleep(0.1)


def test_the_hostile_files_are_still_listed_and_readable(signals_server: Server) -> None:
    """The speed is optional data: a bad one makes no run unreadable."""
    with signals_server.client() as c:
        runs = {r["name"]: r for r in c.get("/api/v1/runs").json()}
    assert set(runs) == set(RUNS)
    assert not any(r.get("error") for r in runs.values()), runs

