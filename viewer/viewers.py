"""The Rerun and viser viewers the web page embeds, started with the server and told what to show.

`viewer.rerun_view` and `viewer.viser_view` do the drawing; this module owns their life cycle
(start on the server's host and ports, stop with it), keeps the current selection (run, frame,
models) and forwards it. Showing a whole run in Rerun takes a while, so selections are applied
on a background thread, newest first: the request returns at once and a burst of selections
(scrubbing the timeline) costs one update, not one per step. While a live drive holds the viser
scene (`viewer.live_views`), the selection waits for viser and is shown when the drive ends
(`refresh`); viser is told the API page's origins, the only other pages it answers.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from viewer.live import LiveModels, Ready
from viewer.settings import Settings
from viewer.store import RunStore

log = logging.getLogger("multinet_view.viewers")


@dataclass(frozen=True)
class Selection:
    run: str
    frame: int
    models: tuple[str, ...] = ()
    counterfactual: bool = False  # also the first model under every mode (the page's toggle)


@dataclass
class Viewer:
    """One embedded viewer: the running service, or why there is none."""

    service: Any = None
    url: str | None = None
    reason: str | None = "not started"

    def public(self) -> dict[str, Any]:
        return {
            "available": self.service is not None,
            # Rerun's URL changes with every shown run (viewer.rerun_view.RerunService)
            "url": getattr(self.service, "viewer_url", None) or self.url,
            "reason": None if self.service is not None else self.reason,
            "generation": getattr(self.service, "generation", None),
        }


@dataclass
class ViewServices:
    settings: Settings
    store: RunStore
    live: LiveModels
    rerun: Viewer = field(default_factory=Viewer)
    viser: Viewer = field(default_factory=Viewer)
    counterfactuals: Any = None  # viewer.counterfactuals.LiveCounterfactuals, set by Services
    selection: Selection | None = None
    _wanted: Selection | None = None
    _shown_run: tuple[Any, ...] | None = None
    _viser_shown: tuple[Any, ...] | None = None
    _wake: threading.Event = field(default_factory=threading.Event)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        """Start the viewers on a thread (they take seconds): the API answers meanwhile."""
        self.rerun = Viewer(reason="starting" if self.settings.rerun else "disabled (--no-rerun)")
        self.viser = Viewer(reason="starting" if self.settings.viser else "disabled (--no-viser)")
        self._thread = threading.Thread(target=self._run, name="views", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self._start_viewers()
        if not self._stop.is_set():
            self._apply_loop()

    def _start_viewers(self) -> None:
        s = self.settings
        if s.rerun:  # served by the API itself: recordings in the workspace's cache, no port
            self.rerun = _start("viewer.rerun_view", "RerunService",
                                (Path(s.workspace) / ".cache" / "rerun",))
        else:
            self.rerun = Viewer(reason="disabled (--no-rerun)")
        if s.viser:
            self.viser = _start("viewer.viser_view", "ViserScene",
                                (s.host, s.viser_port_effective, page_origins(s)))
        else:
            self.viser = Viewer(reason="disabled (--no-viser)")

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=30)  # a viewer still starting finishes first
        for viewer in (self.rerun, self.viser):
            if viewer.service is not None:
                try:
                    viewer.service.stop()
                except Exception:  # noqa: BLE001 - stopping must not stop the shutdown
                    log.exception("stopping a viewer failed")

    def public(self) -> dict[str, Any]:
        sel = self.selection
        viser = self.viser.public()
        if getattr(self.viser.service, "held", False):
            viser["reason"] = ("a live drive shows in the 3D scene; the selection is shown "
                               "when it ends")
        return {
            "rerun": self.rerun.public(),
            "viser": viser,
            "selection": None
            if sel is None
            else {"run": sel.run, "frame": sel.frame, "models": list(sel.models),
                  "counterfactual": sel.counterfactual},
        }

    def select(self, selection: Selection) -> None:
        """Show this moment; applied in the background, the latest selection wins."""
        self.selection = self._wanted = selection
        self._wake.set()

    def _apply_loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait()
            self._wake.clear()
            wanted = self._wanted
            if wanted is None or self._stop.is_set():
                continue
            try:
                self._apply(wanted)
            except Exception:  # noqa: BLE001 - a viewer failing must not take the server down
                log.exception("showing %s in the viewers failed", wanted)

    def _apply(self, sel: Selection) -> None:
        entry = self.store.get(sel.run)
        predictions = self._ready_predictions(sel)
        cf = self._ready_counterfactual(sel, entry)  # (model, RunCounterfactuals) or None
        key = (sel.run, entry.stamp, tuple(sorted(predictions)), cf and cf[0])
        if key != self._shown_run:
            if self.rerun.service is not None and hasattr(self.rerun.service, "show_run"):
                # each model in its palette colour, as on the page; every mode in its own
                self.rerun.service.show_run(
                    entry.path, predictions=predictions, colors=self.model_colors(),
                    counterfactuals={cf[0]: (cf[1].values, cf[1].modes)} if cf else None)
            self._shown_run = key
        self._apply_viser(sel, entry, predictions, key, cf)

    def _ready_counterfactual(self, sel: Selection, entry: Any) -> tuple[str, Any] | None:
        """The first model's counterfactuals when the page asks for them and they are ready;
        they start computing otherwise (and the selection is shown again when done)."""
        from viewer.counterfactuals import RunCounterfactuals

        if not sel.counterfactual or not sel.models or self.counterfactuals is None:
            return None
        try:
            result = self.counterfactuals.run(sel.models[0], entry)
        except (KeyError, ValueError):
            return None
        if isinstance(result, RunCounterfactuals):
            return sel.models[0], result
        if not hasattr(result, "reason"):  # pending: look again when done
            threading.Timer(1.0, self._retry, args=(sel,)).start()
        return None

    def _apply_viser(self, sel: Selection, entry: Any, predictions: dict[str, Any],
                     key: tuple[Any, ...], cf: tuple[str, Any] | None = None) -> None:
        """The moment in viser, unless a live drive holds the scene: then the selection
        waits, and `refresh` (called when the drive lets go) shows it."""
        from viewer.viser_view import Counterfactual, SceneHeld

        scene = self.viser.service
        if scene is None or not hasattr(scene, "show_moment"):
            return
        counterfactual = None
        if cf is not None:
            names = np.asarray(entry.run.behavioral_names)
            counterfactual = Counterfactual(cf[1].values, cf[1].modes,
                                            names[entry.label_state().behavioral])
        try:
            if key != self._viser_shown:
                self._viser_shown = None
                scene.show_run(entry.path, predictions=predictions, colors=self.model_colors(),
                               counterfactual=counterfactual)
                self._viser_shown = key
            scene.show_moment(sel.frame, {m: v[sel.frame] for m, v in predictions.items()})
        except SceneHeld:
            self._viser_shown = None  # drawn again from scratch once the drive ends

    def refresh(self) -> None:
        """Show the current selection in viser again (a live drive let go of the scene)."""
        self._viser_shown = None
        self._wake.set()

    def model_colors(self) -> dict[str, str]:
        """Each workspace model's colour for life, as the page has it (`viewer.model_colours`)."""
        from viewer.model_colours import model_colours

        try:
            return model_colours(self.live.workspace.models, (m.name for m in self.live.models()))
        except Exception:  # noqa: BLE001 - a colour lookup never stops a view
            log.exception("listing the models for their colours failed")
            return {}

    def _ready_predictions(self, sel: Selection) -> dict[str, Any]:
        """Predictions of the selected models that are ready; the others start computing."""
        entry = self.store.get(sel.run)
        out: dict[str, Any] = {}
        for model in sel.models:
            try:
                result = self.live.run_predictions(model, entry)
            except (KeyError, ValueError):
                continue
            if isinstance(result, Ready):
                out[model] = result.values
            else:  # look again when they are done
                threading.Timer(1.0, self._retry, args=(sel,)).start()
        return out

    def _retry(self, sel: Selection) -> None:
        if self._wanted == sel:
            self._shown_run = self._viser_shown = None
            self._wake.set()


def page_origins(s: Settings) -> tuple[str, ...]:
    """The API page's origins, the only pages besides viser's own that may use viser."""
    from viewer.loopback import is_loopback, loopback_origins

    if not s.port:  # an app made in-process on port 0: its page's port is not known here
        return ()
    host = s.host.strip("[]")
    extra = () if is_loopback(host) or host in ("0.0.0.0", "::", "") else (
        f"http://[{host}]:{s.port}" if ":" in host else f"http://{host}:{s.port}",)
    return (*loopback_origins(s.port), *extra)


def _start(module: str, cls: str, args: tuple[Any, ...]) -> Viewer:
    """Import and start one viewer service; a failure is kept as the reason, not raised."""
    import importlib

    try:
        service = getattr(importlib.import_module(module), cls)(*args)
        if hasattr(service, "start"):
            service.start()
    except ModuleNotFoundError as e:
        return Viewer(reason=f"{module} is not available ({e})")
    except Exception as e:  # noqa: BLE001 - a viewer that cannot start leaves the API running
        log.warning("%s could not start: %s", cls, e)
        return Viewer(reason=f"{cls} could not start: {e}")
    url = getattr(service, "viewer_url", None) or getattr(service, "url", None)
    return Viewer(service=service, url=str(url) if url else None, reason=None)
