"""A live drive: a model drives the simulated world in real time and a person can take over.

This is the paper's loop, in a browser: the network drives (operation mode autonomous), a person
holds a key or a gamepad button to correct it (correctional), releases to hand back; the
simulated safety driver stays as a fallback. Every session is written as a run, with the
behavioral mode as switched and who drove each frame, so its correction segments are DAgger data.

`LiveSession` owns one thread that runs `multinet.sim.SteppedDrive` at 30 Hz on the monotonic
clock: frame k is due at t0 + k * DT. The thread never waits on a viewer or a browser: it
publishes each frame by swapping one reference (`latest`) and setting an event; the views
(`viewer.live_views`) take the newest frame when they are ready and skip the rest. When the
thread falls more than a frame behind it does not catch up in a burst: it re-anchors its clock
and counts an overrun. The run's timestamps are simulated time (frame * DT), as in every sim run.

The run is closed in a `finally`: a session stopped, timed out, abandoned by its browser or
failing in the policy still publishes a valid run of the frames it drove.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from multinet.modes import BEHAVIORAL_NAMES, OperationMode, parse_behavioral
from multinet.runs import RunWriter
from multinet.sim import DT, FRAME_RATE, SteppedDrive, Tick
from multinet.sim.drive import PERSON_TOOK_OVER, Policy, sim_attrs, store_world_and_trace
from multinet.takeover_cue import WINDOW_S, SecondOpinion, TakeoverCue
from multinet.trajectory import CameraParams, CarParams

State = Literal["starting", "driving", "ended"]
PERSON = "person"  # the pilot when no model drives: the person's frames are expert frames
STATS_WINDOW = 300  # ticks (10 s) for the live rate and jitter
FLUSH_FRAMES = 30  # frames between flushes of the partial run (multinet.recovery salvages them)


class LiveDriveError(ValueError):
    """A live drive that cannot start or do what was asked; the message says why and the fix."""


@dataclass(frozen=True)
class LiveConfig:
    """What a live session drives: the model (None: the person drives), mode, world, limits."""

    model: str | None = None
    mode: str = "direct"
    world_seed: int = 0  # 0: the sample workspace's first world
    condition: str = "day"
    seed: int = 0  # the drive's seed: start point, expert noise, lead car
    start_s: float | None = None  # arc length to start at; None: drawn from the seed
    safety: bool = True  # the simulated safety driver corrects when the person does not
    max_seconds: float = 600.0  # a session ends itself after this much driving
    jpeg_quality: int = 80
    takeover_timeout_s: float = 0.5  # a held takeover with no input for this long lets go
    torch_threads: int = 1  # one thread: per-frame tensors are small (docs/SIMULATOR.md)
    inference: Literal["latest", "every-frame"] = "latest"  # see LatestPrediction
    # nobody steering or watching for this long ends the drive (viewer.live_sessions): a drive
    # started over REST with no WebSocket must not run its whole max_seconds unseen
    unattended_s: float = 30.0
    # the disagreement gauge: a second model asked about every moment the first drives, and
    # a cue while their disagreement is at least `cue_threshold` (multinet.takeover_cue)
    second_model: str | None = None
    cue_threshold: float | None = None
    cue_window_s: float = WINDOW_S  # a takeover this soon after a cue was prompted by it

    def __post_init__(self) -> None:
        try:
            parse_behavioral(self.mode)
        except ValueError as e:
            raise LiveDriveError(str(e)) from None
        if not 0 < self.max_seconds <= 3600:
            raise LiveDriveError(f"max_seconds must be in (0, 3600], got {self.max_seconds}")
        if not 1 <= self.jpeg_quality <= 100:
            raise LiveDriveError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        if self.inference not in ("latest", "every-frame"):
            raise LiveDriveError(f"inference must be 'latest' or 'every-frame', got "
                                 f"{self.inference!r}")
        if not 0 < self.unattended_s <= 3600:
            raise LiveDriveError(f"unattended_s must be in (0, 3600], got {self.unattended_s}")
        if self.second_model is not None and self.model is None:
            raise LiveDriveError("a second model is compared with the model that drives; "
                                 "choose a model to drive first")
        if self.cue_threshold is not None and self.second_model is None:
            raise LiveDriveError("the cue's threshold applies to the disagreement with a second "
                                 "model; choose one")
        if self.cue_threshold is not None and not (math.isfinite(self.cue_threshold)
                                                   and self.cue_threshold > 0):
            raise LiveDriveError(f"cue_threshold must be a positive number, got "
                                 f"{self.cue_threshold}")
        if not (math.isfinite(self.cue_window_s) and 0 < self.cue_window_s <= 60):
            raise LiveDriveError(f"cue_window_s must be in (0, 60], got {self.cue_window_s}")
        if not self.takeover_timeout_s > 0:
            raise LiveDriveError(f"takeover_timeout_s must be positive, got "
                                 f"{self.takeover_timeout_s}")


@dataclass(frozen=True)
class ControlInput:
    """The person's hands: hold `takeover` to correct, steer and motor in [0, 1]."""

    takeover: bool = False
    steer: float = 0.5
    motor: float = 0.5
    seq: int = 0  # the client's counter, echoed back once actuated
    received: float = 0.0  # time.monotonic() when the server got it


@dataclass(frozen=True)
class LiveFrame:
    """One published frame: the tick and what the views and the page show beside it."""

    tick: Tick
    t: float  # simulated seconds since the start
    autonomy: float | None  # percent so far
    corrections: int
    input_seq: int  # the last input actuated (latency measurements match it)
    rate_hz: float
    jitter_ms: float
    wall: float  # time.monotonic() when the frame was actuated
    prediction_age: int = 0  # frames between the prediction's input and this frame
    disagreement: float | None = None  # with the second model (multinet.takeover_cue)
    cue: bool = False  # the take-over cue is on


@dataclass
class LoopStats:
    """Tick periods and the time from a person's input to its actuation, for the note and UI."""

    periods: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))
    all_periods: list[float] = field(default_factory=list)
    busy: list[float] = field(default_factory=list)  # seconds of work per tick
    latencies: list[float] = field(default_factory=list)  # input received -> actuated, seconds
    ages: list[int] = field(default_factory=list)  # frames old, of each actuated prediction
    gc_pauses: list[float] = field(default_factory=list)  # seconds, of each garbage collection
    overruns: int = 0  # ticks that came more than a period late (the clock re-anchored)

    def live(self) -> tuple[float, float]:
        if not self.periods:
            return 0.0, 0.0
        p = np.asarray(self.periods)
        return float(1.0 / p.mean()), float(p.std() * 1000)

    def summary(self) -> dict[str, Any]:
        def ms(values: list[float], q: float) -> float | None:
            return round(float(np.quantile(values, q)) * 1000, 3) if values else None

        p = self.all_periods
        return {
            "ticks": len(p) + 1 if p else 0,
            "rate_hz": round(1.0 / float(np.mean(p)), 3) if p else None,
            "period_ms": {"mean": round(float(np.mean(p)) * 1000, 3) if p else None,
                          "std": round(float(np.std(p)) * 1000, 3) if p else None,
                          "p50": ms(p, 0.5), "p99": ms(p, 0.99), "max": ms(p, 1.0)},
            "busy_ms": {"mean": round(float(np.mean(self.busy)) * 1000, 3) if self.busy else None,
                        "p99": ms(self.busy, 0.99)},
            "input_to_actuation_ms": {"n": len(self.latencies), "p50": ms(self.latencies, 0.5),
                                      "max": ms(self.latencies, 1.0)},
            "prediction_age_frames": {
                "mean": round(float(np.mean(self.ages)), 3) if self.ages else None,
                "max": int(max(self.ages)) if self.ages else None},
            "gc_ms": {"n": len(self.gc_pauses), "max": ms(self.gc_pauses, 1.0)},
            "overruns": self.overruns,
        }


class LatestPrediction:
    """A policy run on its own thread: each call hands it the newest input, returns the newest
    answer.

    A network forward pass measured 3-5 ms on an idle core but 19 ms on the shared, loaded
    2-core machine; called in the control loop it would stretch the 33 ms frame. Here the loop
    never waits for the network (except for the first answer): it actuates the latest
    prediction, made from a frame `age` frames old (0 when the network keeps up), as a car's
    controller runs beside its slower perception. The network takes the newest frame whenever
    it is free, so it drops frames, never the loop. `every-frame` inference skips this wrapper.
    """

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.age = 0  # frames between the input of the answer returned and the newest input
        self.error: BaseException | None = None
        self._wanted: tuple[int, Any, int] | None = None
        self._answer: tuple[int, np.ndarray] | None = None
        self._asked = 0
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="live-policy", daemon=True)
        self._thread.start()

    def __call__(self, images: Any, mode: int) -> np.ndarray:
        with self._cv:
            if self.error is not None:
                raise self.error
            self._asked += 1
            self._wanted = (self._asked, images, mode)
            self._cv.notify_all()
            while self._answer is None and self.error is None:
                self._cv.wait(1.0)  # the very first answer only
            if self.error is not None:
                raise self.error
            asked, answer = self._answer  # type: ignore[misc]
            self.age = self._asked - asked
            return answer

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._wanted is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                asked, images, mode = self._wanted  # type: ignore[misc]
                self._wanted = None
            try:
                answer = np.asarray(self.policy(images, mode), dtype=np.float64)
            except BaseException as e:  # noqa: BLE001 - handed to the loop, which ends the drive
                with self._cv:
                    self.error = e
                    self._cv.notify_all()
                return
            with self._cv:
                self._answer = (asked, answer)
                self._cv.notify_all()

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(5.0)


class LiveSession:
    """One live drive on its own thread; thread-safe setters for the person's input and mode."""

    def __init__(self, config: LiveConfig, policy: Policy, out_path: Path, *, name: str,
                 model_modes: tuple[str, ...] = BEHAVIORAL_NAMES,
                 camera: CameraParams | None = None) -> None:
        self.config, self.policy, self.out_path, self.name = config, policy, Path(out_path), name
        self.model_modes = model_modes
        self.camera = camera or CameraParams()
        self.car = CarParams()
        self.state: State = "starting"
        self.reason: str | None = None  # why it ended
        self.error: str | None = None
        self.run_path: Path | None = None  # set once the run is published
        self.latest: LiveFrame | None = None
        self.world: Any = None  # the World, once generated (the views draw it)
        self.stats = LoopStats()
        self.new_frame = threading.Event()  # set on every published frame (views wait on it)
        self.ended = threading.Event()
        self._input = ControlInput()
        self._mode = parse_behavioral(config.mode)
        self._mode_wanted = self._mode
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"live-drive {name}", daemon=True)
        self._latest_policy: LatestPrediction | None = None
        self._gc_start: float | None = None
        self._frames = 0
        self._corrected = 0
        self._corrections = 0
        self.opinion = policy if isinstance(policy, SecondOpinion) else None  # the gauge
        self.cue = (TakeoverCue(config.cue_threshold, config.cue_window_s, FRAME_RATE)
                    if self.opinion is not None and config.cue_threshold is not None else None)

    # ---- control, from any thread ------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self, reason: str = "stopped", timeout: float = 30.0) -> None:
        """End the drive and wait until the run is written (or `timeout` passes)."""
        if self.reason is None:
            self.reason = reason
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def set_input(self, *, takeover: bool, steer: float, motor: float, seq: int) -> None:
        for name, v in (("steer", steer), ("motor", motor)):
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise LiveDriveError(f"{name} must be a number in [0, 1], got {v!r}")
        self._input = ControlInput(bool(takeover), float(steer), float(motor), int(seq),
                                   time.monotonic())

    def set_mode(self, mode: str) -> None:
        """Switch the behavioral mode; applied at the next frame."""
        try:
            wanted = parse_behavioral(mode)
        except ValueError as e:
            raise LiveDriveError(str(e)) from None
        if self.config.model is not None and wanted.name.lower() not in self.model_modes:
            raise LiveDriveError(f"model {self.config.model!r} was not trained on mode "
                                 f"{wanted.name.lower()!r}; it knows {', '.join(self.model_modes)}")
        self._mode_wanted = wanted

    @property
    def mode(self) -> str:
        return self._mode.name.lower()

    def status(self) -> dict[str, Any]:
        """What the page shows: state, pilot, modes, autonomy, corrections, loop rate."""
        f = self.latest
        rate, jitter = self.stats.live()
        return {
            "name": self.name, "state": self.state, "model": self.config.model or PERSON,
            "mode": self.mode, "frames": self._frames, "seconds": round(self._frames * DT, 3),
            "operation": f.tick.operation.name.lower() if f else None,
            "autonomy": _round(self._autonomy()), "corrections": self._corrections,
            "rate_hz": round(rate, 2), "jitter_ms": round(jitter, 2),
            "overruns": self.stats.overruns, "reason": self.reason, "error": self.error,
            "run": self.run_path.name if self.run_path else None,
            **self._gauge_status(f),
        }

    def _gauge_status(self, f: LiveFrame | None) -> dict[str, Any]:
        """The gauge's part of the status: the second model, the latest disagreement, the cue."""
        if self.opinion is None:
            return {"second_model": None}
        return {"second_model": self.config.second_model,
                "disagreement": None if f is None else _round_sig(f.disagreement),
                "gauge_error": self.opinion.error,
                "cue": None if self.cue is None else {**self.cue.summary(), "on": self.cue.on}}

    def wait(self, timeout: float | None = None) -> bool:
        return self.ended.wait(timeout)

    # ---- the loop ------------------------------------------------------------------------

    def _run(self) -> None:
        import torch

        from multinet.sim import World

        threads = torch.get_num_threads()
        torch.set_num_threads(self.config.torch_threads)
        writer: RunWriter | None = None
        drive: SteppedDrive | None = None
        latest: LatestPrediction | None = None
        try:
            c = self.config
            self.world = World.generate(c.world_seed, c.condition)
            if c.inference == "latest" and c.model is not None:
                latest = LatestPrediction(self.policy)
            drive = SteppedDrive(self.world, latest or self.policy, self._mode, seed=c.seed,
                                 start_s=c.start_s, use_safety=c.safety, car=self.car,
                                 camera=self.camera,
                                 predict_always=c.model is not None)
            writer = RunWriter(
                self.out_path, height=self.camera.height, width=self.camera.width,
                jpeg_quality=c.jpeg_quality, frame_rate=FRAME_RATE, source="multinet.sim",
                attrs=sim_attrs(self.world, drive.episode, self.camera, c.seed,
                                f"live:{c.model or PERSON}"))
            self.state = "driving"
            self._latest_policy = latest
            # A server holds millions of long-lived objects (FastAPI, torch, viser, rerun):
            # a full collection of them measured ~0.5 s, stalling the loop. Frozen, they are
            # skipped; what the drive allocates is still collected (and timed, in the stats).
            gc.freeze()
            gc.callbacks.append(self._time_gc)
            self._loop(drive, writer)
        except Exception as e:  # noqa: BLE001 - a failing policy ends the drive, not the server
            self.error = f"{type(e).__name__}: {e}"
            self.reason = self.reason or "failed"
        finally:
            if self._time_gc in gc.callbacks:
                gc.callbacks.remove(self._time_gc)
            if latest is not None:
                latest.close()
            torch.set_num_threads(threads)
            self._close(writer, drive)
            self.state = "ended"
            self.ended.set()
            self.new_frame.set()

    def _time_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_start = time.perf_counter()
        elif self._gc_start is not None:
            self.stats.gc_pauses.append(time.perf_counter() - self._gc_start)
            self._gc_start = None

    def _loop(self, drive: SteppedDrive, writer: RunWriter) -> None:
        limit = max(1, round(self.config.max_seconds * FRAME_RATE))
        t0, k, last = time.monotonic(), 0, None
        while not self._stop.is_set():
            due = t0 + k * DT
            wait = due - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                break
            now = time.monotonic()
            if now - due > DT:  # more than a frame late: drop the backlog, keep the period
                self.stats.overruns += 1
                t0 = now - k * DT
            if last is not None:
                self.stats.periods.append(now - last)
                self.stats.all_periods.append(now - last)
            last = now
            self._tick(drive, writer, now)
            k += 1
            if self._frames >= limit:
                self.reason = self.reason or "time limit"
                break

    def _tick(self, drive: SteppedDrive, writer: RunWriter, now: float) -> None:
        if self._mode_wanted != self._mode:
            drive.set_mode(self._mode_wanted)
            self._mode = self._mode_wanted
        inp = self._input
        fresh = now - inp.received < self.config.takeover_timeout_s
        person, op = None, OperationMode.CORRECTIONAL
        if self.config.model is None:  # the person drives: expert frames, stopped without input
            person, op = ((inp.steer, inp.motor) if fresh else (0.5, 0.5)), OperationMode.EXPERT
        elif inp.takeover and fresh:
            person = (inp.steer, inp.motor)
        tick = drive.step(person, person_operation=op)
        writer.append(tick.left, tick.right, timestamp=tick.frame * DT, steer=tick.steer,
                      motor=tick.motor, behavioral=int(tick.behavioral),
                      operation=int(tick.operation))
        if (tick.frame + 1) % FLUSH_FRAMES == 0:  # a killed server loses at most this much
            writer.flush()
        done = time.monotonic()
        self.stats.busy.append(done - now)
        if person is not None and inp.seq != getattr(self.latest, "input_seq", -1):
            self.stats.latencies.append(done - inp.received)
        self._count(tick)
        age = self._latest_policy.age if self._latest_policy is not None else 0
        if tick.operation == OperationMode.AUTONOMOUS:
            self.stats.ages.append(age)
        rate, jitter = self.stats.live()
        value = self.opinion.latest if self.opinion is not None else None
        cue = self.cue is not None and self.cue.update(tick.frame, value,
                                                       tick.takeover == PERSON_TOOK_OVER)
        self.latest = LiveFrame(tick, tick.frame * DT, self._autonomy(), self._corrections,
                                inp.seq, rate, jitter, done, age, value, cue)
        self.new_frame.set()

    def _count(self, tick: Tick) -> None:
        corrected = tick.operation == OperationMode.CORRECTIONAL
        was = self.latest is not None and self.latest.tick.operation == OperationMode.CORRECTIONAL
        self._corrections += int(corrected and not was)
        self._corrected += int(corrected)
        self._frames += 1

    def _autonomy(self) -> float | None:
        """(1 - correction time / elapsed time) x 100; None while a person drives (expert)."""
        if self._frames == 0 or self.config.model is None:
            return None
        return (1.0 - self._corrected / self._frames) * 100.0

    def _close(self, writer: RunWriter | None, drive: SteppedDrive | None) -> None:
        """Publish the run of the frames driven so far; nothing when no frame was driven."""
        if writer is None:
            return
        try:
            if self._frames == 0:
                writer.abort()
                return
            if drive is not None:
                writer.set_attrs(takeovers=drive.takeover_attrs(),
                                 policy=self.config.model or PERSON,
                                 live=({**self.stats.summary(),
                                                  "reason": self.reason, "error": self.error,
                                        **self._gauge_status(None)}))
                store_world_and_trace(writer, drive.episode.world, drive.episode)
            self.run_path = writer.close()
        except Exception as e:  # noqa: BLE001 - say why the run could not be written
            writer.abort()
            self.error = f"the run could not be written: {e}"


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 2)


def _round_sig(value: float | None) -> float | None:
    """A disagreement (often 1e-4 and less) to 4 significant digits."""
    return None if value is None else float(f"{value:.4g}")


__all__ = [
    "PERSON",
    "ControlInput",
    "LiveConfig",
    "LiveDriveError",
    "LiveFrame",
    "LiveSession",
    "LoopStats",
]
