"""The Drive tab as the live-drive browser tests start it (test_drive, test_drive_issue17)."""

from __future__ import annotations

MODEL = "multinet_s0"  # an untrained network: outputs near 0.5, so the car creeps or stands
DRIVE = "#tab-drive"


def start_drive(page, mode: str = "direct") -> None:  # noqa: ANN001
    """Start a live drive of MODEL from the Drive tab; back once this page steers it.

    A cold server's first drive loads torch and the model and generates its world while the
    page's predictions compute beside it on 2 cores: past 90 s once in a full idle run."""
    page.click("[role=tab][data-tab=drive]")
    page.wait_for_selector(f"[data-drive-model] option[value='{MODEL}']", state="attached")
    page.select_option("[data-drive-model]", MODEL)
    page.select_option("[data-drive-form] [name=mode]", mode)
    page.click("[data-drive-start]")
    page.wait_for_selector(f"{DRIVE}[data-drive-state='driving'][data-drive-role='controller']",
                           timeout=180_000)
    page.wait_for_selector(f"{DRIVE}[data-frame]", timeout=120_000)
