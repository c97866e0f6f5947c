"""The page's pure JavaScript modules (alignment, scoring display, URL state, palette use) are
tested with Node's own test runner in tests/js/; this runs them from the README's test command,
so a failing JavaScript test fails the suite with Node's output. Node is required, not optional:
without it the tests fail saying how to install it (`.ci/run` installs Debian's nodejs)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
JS_TESTS = ROOT / "tests" / "js"


MIN_NODE = (20, 19)  # ES modules in plain .js files without a package.json (syntax detection)


def _node() -> str:
    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.fail("node is missing: install Debian's nodejs (apt-get install nodejs), "
                    "then run `node --test tests/js/`")
    version = subprocess.run([node, "--version"], capture_output=True, text=True, timeout=30)
    found = tuple(int(x) for x in version.stdout.strip().lstrip("v").split(".")[:2])
    if found < MIN_NODE:
        pytest.fail(f"node {version.stdout.strip()} is too old for tests/js/: "
                    f"Node {MIN_NODE[0]}.{MIN_NODE[1]} or newer is needed")
    return node


def test_the_javascript_unit_tests_pass() -> None:
    assert sorted(p.name for p in JS_TESTS.glob("*.test.js")), "no JavaScript tests in tests/js/"
    proc = subprocess.run([_node(), "--test", "tests/js/"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"node --test tests/js/ failed:\n{out}"
    assert "# fail 0" in out and "# pass 0" not in out, out

