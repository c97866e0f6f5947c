"""The Rerun web viewer's files (its wasm and JavaScript glue), served from the API's own port.

The rerun-sdk wheel carries the web viewer inside its `rerun` binary, not as files, and only
hands them out through its own HTTP server (`rerun --serve-web`). Serving the viewer from that
server would leave a second port open to every local web page, so at first start the files are
copied once out of it: the binary runs for a second with `--bind 127.0.0.1` on a free port,
pointed at a placeholder URL (so it hosts no gRPC server and holds no data), the few files are
fetched, checked and written atomically into the user's cache, keyed by the rerun version, and
the child is stopped. From then on the API serves them (`viewer.routers.rerun`), behind the
same Host and Origin checks as everything else, and no Rerun port exists at all.

What is fetched and why (the wheel's `index.html` is not: it loads Google Fonts and an
analytics script on app.rerun.io; our own page `web/rerun/index.html` replaces it):
- `re_viewer.js`: the wasm-bindgen glue (a classic script defining `wasm_bindgen`);
- `re_viewer_bg.wasm`: the viewer itself (about 43 MB);
- `favicon.ico`: so a tab opened on the viewer asks nothing of anyone else.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from pathlib import Path

from multinet.atomic import fsync_dir

VIEWER_FILES = {  # name -> media type
    "re_viewer.js": "text/javascript",
    "re_viewer_bg.wasm": "application/wasm",
    "favicon.ico": "image/x-icon",
}
WASM_MAGIC = b"\0asm"
# the placeholder the child is pointed at: it never connects, it only makes the binary serve
# the viewer files without starting a gRPC server of its own
PLACEHOLDER_URL = "http://127.0.0.1:9/placeholder.rrd"


class RerunWebError(RuntimeError):
    """The web viewer's files could not be had from the rerun-sdk wheel; the message says why."""


def rerun_version() -> str:
    import rerun as rr

    return str(rr.__version__)


def rerun_executable() -> Path:
    """The `rerun` binary of the installed rerun-sdk wheel (it carries the web viewer files)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.exists():
        raise RerunWebError(f"no rerun binary at {exe}; reinstall rerun-sdk")
    return exe


def cache_dir() -> Path:
    """`$XDG_CACHE_HOME/multinet-view/rerun-web/<rerun version>` (default under ~/.cache)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "multinet-view" / "rerun-web" / rerun_version()


def _free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the child ends when this process ends, even if it is killed."""
    with contextlib.suppress(Exception):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _fetch_all(base: str, timeout: float) -> dict[str, bytes]:
    deadline = time.monotonic() + timeout
    out: dict[str, bytes] = {}
    for name in VIEWER_FILES:
        while True:
            try:
                with urllib.request.urlopen(f"{base}/{name}", timeout=30) as r:  # noqa: S310
                    out[name] = r.read()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
    return out


def _check(files: dict[str, bytes]) -> None:
    if not files["re_viewer_bg.wasm"].startswith(WASM_MAGIC):
        raise RerunWebError("the rerun binary served a re_viewer_bg.wasm that is not wasm")
    if b"WebHandle" not in files["re_viewer.js"]:
        raise RerunWebError("the rerun binary served a re_viewer.js without WebHandle")


def extract_viewer_files(target: Path, timeout: float = 60.0) -> None:
    """Run the wheel's binary once on a loopback port, fetch the files, write them to `target`."""
    port = _free_loopback_port()
    cmd = [str(rerun_executable()), "--serve-web", "--bind", "127.0.0.1",
           "--web-viewer-port", str(port), PLACEHOLDER_URL]
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        try:
            files = _fetch_all(f"http://127.0.0.1:{port}", timeout)
        except OSError as e:
            log.seek(0)
            tail = log.read()[-400:].decode(errors="replace").strip()
            raise RerunWebError(
                f"the rerun web viewer files could not be fetched: {e} {tail}") from None
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    _check(files)
    _write_atomically(target, files)


def _write_atomically(target: Path, files: dict[str, bytes]) -> None:
    """All files into a hidden sibling folder, fsynced, then renamed into place at once."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial")
    tmp.mkdir()
    try:
        for name, data in files.items():
            with open(tmp / name, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        fsync_dir(tmp)
        try:
            os.rename(tmp, target)
        except OSError:  # another server made it meanwhile: theirs is as good
            if not viewer_files_ready(target):
                raise
    finally:
        if tmp.exists():
            for p in tmp.iterdir():
                p.unlink()
            tmp.rmdir()
    fsync_dir(target.parent)


def viewer_files_ready(folder: Path) -> bool:
    if not all((folder / name).is_file() for name in VIEWER_FILES):
        return False
    with open(folder / "re_viewer_bg.wasm", "rb") as fh:
        return fh.read(4) == WASM_MAGIC


def ensure_viewer_files(folder: Path | None = None) -> Path:
    """The folder holding the viewer files, copied out of the wheel first if absent."""
    folder = folder or cache_dir()
    if not viewer_files_ready(folder):
        extract_viewer_files(folder)
    return folder


__all__ = [
    "VIEWER_FILES",
    "RerunWebError",
    "cache_dir",
    "ensure_viewer_files",
    "extract_viewer_files",
    "rerun_executable",
    "rerun_version",
    "viewer_files_ready",
]
