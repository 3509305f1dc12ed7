"""The 3D view's port is chosen per instance: a free port unless OHRC_VISER_PORT says
which, so that two apps on one machine never collide."""

from __future__ import annotations

from urllib.parse import urlparse

from server.core.settings import Settings
from server.review.view3d import Viewer


def test_without_ohrc_viser_port_each_instance_takes_a_free_port(tmp_path):
    settings = Settings.from_env({}, data_dir=tmp_path)
    assert settings.viser_port == 0
    assert Settings.from_env({"OHRC_VISER_PORT": "9123"}, data_dir=tmp_path).viser_port == 9123
    first, second = Viewer("127.0.0.1", 0), Viewer("127.0.0.1", 0)
    try:
        ports = [urlparse(viewer.url()).port for viewer in (first, second)]
        assert ports[0] != ports[1] and all(port and port > 0 for port in ports)
    finally:
        first.stop()
        second.stop()
