"""The Rerun web viewer, served offline on 127.0.0.1, opens the gRPC stream of the shown run."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.rerun_view import RerunService


@pytest.mark.slow
@pytest.mark.browser
def test_web_viewer_streams_the_run_in_chromium(browser, make_run):
    n = 48
    run = make_run(n=n, behavioral=np.array([0] * 20 + [2] * 16 + [1] * 12),
                   operation=np.array([1] * 30 + [2] * 6 + [1] * 12),
                   steer=0.5 + 0.2 * np.sin(np.arange(n) / 6), encoding="jpeg", name="jpeg.h5")
    with RerunService() as service:
        service.show_run(run)
        page = browser.new_page()
        try:
            with page.expect_response(lambda r: "MessageProxyService/ReadMessages" in r.url
                                      and f":{service.grpc_port}/" in r.url,
                                      timeout=120_000) as info:
                page.goto(service.viewer_url + "&renderer=webgl")
            assert info.value.status == 200
        finally:
            page.close()
