"""The page's palette holder (web/modes.js) against the one palette (viewer/palette.py), through
Node: the colours the page shows before the server's palette arrives are the server's own."""

from __future__ import annotations

import json
import subprocess

from tests.unit.web.test_js_units import ROOT, _node
from viewer import palette


def test_the_page_fallback_colours_are_the_one_palette() -> None:
    """Before the server's palette arrives the page shows the same colours, so nothing flips."""
    script = """
        import('./web/modes.js').then((m) => {
          const names = ['a', 'b', 'c', 'd', 'e', 'f'];
          const of = (keys, fn) => Object.fromEntries(keys.map((k) => [k, fn(k)]));
          console.log(JSON.stringify({
            ground_truth: m.groundTruthColor(),
            fallback: m.fallbackColor(),
            excluded: m.excludedColor(),
            saliency: m.saliencyColor(),
            behavioral: of(['direct', 'follow', 'furtive'], m.modeColor),
            operation: of(['expert', 'autonomous', 'correctional'], m.operationColor),
            models: names.map((k) => m.modelColor(k, names)),
          }));
        });
    """
    proc = subprocess.run([_node(), "--input-type=module", "-e", script], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    page = json.loads(proc.stdout)
    server = palette.public()
    assert page == {k: server[k] for k in ("ground_truth", "fallback", "saliency", "behavioral",
                                           "operation", "models", "excluded")}
