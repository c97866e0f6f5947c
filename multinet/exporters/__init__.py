"""Exporters: a run -> a peer's format, the way back of `multinet.importers`.

Each exporter module has `export(request: ExportRequest) -> Path` and writes atomically (a
temporary name beside the output, then one rename), so an interrupted export leaves nothing:
`mcap.py` (an MCAP file with Foxglove's well-known schemas), `donkeycar.py` (a DonkeyCar tub
v2), `lerobot.py` (a LeRobot v3.0 dataset, one episode per run). The Rerun `.rrd` writer is
the viewer's (`viewer.rerun_view`), since it is a view. The command `multinet-view export FORMAT`
(viewer/commands/export.py) lists the formats; what each keeps and loses is docs/EXPORT.md.
"""

from multinet.exporters.common import ExportError, ExportRequest, RunContent

__all__ = ["ExportError", "ExportRequest", "RunContent"]
