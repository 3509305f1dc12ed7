"""The viser 3D view: one viser server per application process, started on the first
request, showing one DEM's scene (``server.review.scene``) at a time to every client.

Its port: ``OHRC_VISER_PORT`` when set, otherwise a port free when the view first starts
(so that two instances on one machine never collide); the page shows the address.

Where it listens (``listen_host``): ``OHRC_VISER_HOST`` when set; otherwise the app's own
host (``OHRC_HOST``), except that an app with access tokens listening beyond loopback gets
its viser server on 127.0.0.1. viser has no access control of its own: whoever reaches its
port sees the scene, so it is never exposed beyond loopback unless configured to be (then
put it behind a proxy that checks access, or an SSH tunnel).

What the scene holds: the textured terrain (``/terrain/dem``), the reference surface
textured with DEM - reference (``/terrain/reference``, hidden at first), the saved profiles
as polylines (``/profiles/<n>``) with their charts in the GUI panel, and the cameras'
positions and look directions (``/cameras/...``, hidden at first); GUI controls for the
vertical exaggeration and the toggles.
"""

from __future__ import annotations

import io
import socket
import threading
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import trimesh
from PIL import Image

from server.core.access import is_loopback
from server.core.settings import Settings
from server.review.scene import CameraTrack, DrapedProfile, Scene, Surface

LOOPBACK = "127.0.0.1"
WILDCARDS = ("0.0.0.0", "::", "")
EXAGGERATION_RANGE = (0.1, 20.0)
JPEG_QUALITY = 92
AMBIENT_INTENSITY = 3.0
"""About the intensity at which three.js shows a matte texture at its own brightness."""
DEM_RED, REFERENCE_GREEN = (220, 40, 40), (40, 160, 60)
CAMERA_COLOURS = {"left": (255, 170, 0), "right": (0, 170, 255)}


def listen_host(settings: Settings) -> str:
    """The address the viser server binds (the module docstring's rule)."""
    if settings.viser_host:
        return settings.viser_host
    if settings.api_tokens and not is_loopback(settings.host):
        return LOOPBACK
    return settings.host


def free_port(host: str) -> int:
    """A TCP port free on ``host`` now (the system's choice), for this instance's view."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.bind((host if host not in WILDCARDS else "", 0))
        return int(probe.getsockname()[1])


@dataclass(frozen=True)
class Shown:
    """What a loaded scene holds: mesh vertex and face counts, texture (width, height)."""

    vertices: int
    faces: int
    texture_size: tuple[int, int]


class Viewer:
    """A lazily started viser server and the handles of the scene it shows."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.handles: dict[str, Any] = {}
        self._server: Any = None
        self._lock = threading.Lock()

    def server(self) -> Any:
        """The viser server, started on first use."""
        with self._lock:
            if self._server is None:
                import viser

                port = self.port or free_port(self.host)
                self._server = viser.ViserServer(
                    host=self.host, port=port, label="OHRC DEM Studio", verbose=False
                )
            return self._server

    def url(self, request_host: str | None = None) -> str:
        """The client's address (``request_host`` stands in for a wildcard bind)."""
        server = self.server()
        host = server.get_host()
        if host in WILDCARDS:
            host = request_host or LOOPBACK
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{server.get_port()}/"

    def show(self, scene: Scene, exaggeration: float = 1.0) -> Shown:
        """Replace whatever the view showed with ``scene``."""
        server = self.server()
        with self._lock:
            server.scene.reset()
            server.gui.reset()
            server.scene.set_up_direction("+z")
            light_scene(server)
            handles = {
                "dem": server.scene.add_mesh_trimesh(
                    "/terrain/dem",
                    textured_mesh(scene.terrain, scene.texture),
                    scale=(1.0, 1.0, exaggeration),
                )
            }
            if scene.reference is not None and scene.reference_texture is not None:
                handles["reference"] = server.scene.add_mesh_trimesh(
                    "/terrain/reference",
                    textured_mesh(scene.reference, scene.reference_texture),
                    scale=(1.0, 1.0, exaggeration),
                    visible=False,
                )
            for n, profile in enumerate(scene.profiles):
                handles[f"profile:{n}"] = add_polyline(
                    server, f"/profiles/{n}", profile, exaggeration
                )
            for track in scene.cameras:
                handles.update(add_camera(server, track, scene.extent_m))
            self.handles = handles
            add_gui(server, scene, handles, exaggeration)
            aim_camera(server, scene)
        return Shown(
            len(scene.terrain.vertices),
            len(scene.terrain.faces),
            (scene.texture.shape[1], scene.texture.shape[0]),
        )

    def stop(self) -> None:
        """Stop the viser server (if it was started)."""
        with self._lock:
            if self._server is not None:
                self._server.stop()
                self._server = None


def light_scene(server: Any) -> None:
    """Ambient light only: the textures carry the shading (a hillshade, an ortho image),
    which viser's default lights and environment map would wash out."""
    server.scene.configure_default_lights(enabled=False, cast_shadow=False)
    server.scene.configure_environment_map(None)
    server.scene.add_light_ambient("/lights/ambient", intensity=AMBIENT_INTENSITY)


def textured_mesh(surface: Surface, image: np.ndarray) -> trimesh.Trimesh:
    """A surface as a trimesh with a matte texture image (JPEG inside the GLB: a 2048 px
    PNG would take seconds to encode)."""
    ok, jpeg = cv2.imencode(
        ".jpg",
        image if image.ndim == 2 else image[..., ::-1],
        [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY],
    )
    if not ok:
        raise RuntimeError("OpenCV could not encode the texture")
    material = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.open(io.BytesIO(jpeg.tobytes())),
        metallicFactor=0.0,
        roughnessFactor=1.0,
    )
    visual = trimesh.visual.TextureVisuals(uv=surface.uv, material=material)
    return trimesh.Trimesh(surface.vertices, surface.faces, visual=visual, process=False)


def segments(points: np.ndarray) -> np.ndarray:
    """Line segments (M, 2, 3) joining consecutive points whose ends are both finite."""
    pairs = np.stack([points[:-1], points[1:]], axis=1)
    return pairs[np.isfinite(pairs).all(axis=(1, 2))]


def add_polyline(server: Any, name: str, profile: DrapedProfile, exaggeration: float) -> Any:
    """A draped profile as red line segments (gaps left open)."""
    return server.scene.add_line_segments(
        name,
        segments(profile.points),
        DEM_RED,
        thickness=3.0,
        thickness_units="screen",
        scale=(1.0, 1.0, exaggeration),
    )


def add_camera(server: Any, track: CameraTrack, extent_m: float) -> dict[str, Any]:
    """A camera's positions (points) and look directions (segments to the ground)."""
    colour = CAMERA_COLOURS.get(track.name, (255, 255, 255))
    points = server.scene.add_point_cloud(
        f"/cameras/{track.name}/positions",
        track.positions,
        colors=np.tile(np.array(colour, np.uint8), (len(track.positions), 1)),
        point_size=max(extent_m / 20, 1.0),
        point_shape="circle",
        precision="float32",
        visible=False,
    )
    looks = server.scene.add_line_segments(
        f"/cameras/{track.name}/looks",
        np.stack([track.positions, track.ground], axis=1),
        colour,
        thickness=2.0,
        thickness_units="screen",
        visible=False,
    )
    return {f"camera:{track.name}": points, f"look:{track.name}": looks}


def add_gui(server: Any, scene: Scene, handles: dict[str, Any], exaggeration: float) -> None:
    """The panel: title and notes, exaggeration slider, toggles, profile charts."""
    server.gui.add_markdown(
        f"**{scene.label}**  \n`{scene.dem_id}`, texture: "
        f"{scene.texture_kind}" + "".join(f"  \n_{note}_" for note in scene.notes)
    )
    slider = server.gui.add_slider(
        "Vertical exaggeration",
        min=EXAGGERATION_RANGE[0],
        max=EXAGGERATION_RANGE[1],
        step=0.1,
        initial_value=exaggeration,
    )
    scaled = [h for key, h in handles.items() if not key.startswith(("camera:", "look:"))]

    @slider.on_update
    def _(_event: Any) -> None:
        for handle in scaled:
            handle.scale = (1.0, 1.0, float(slider.value))

    add_toggle(server, "OHRC DEM", [handles["dem"]], True)
    if "reference" in handles:
        add_toggle(
            server,
            f"NAC surface (OHRC - NAC, +/- {scene.difference_limit_m:.2f} m)",
            [handles["reference"]],
            False,
        )
    cameras = [h for key, h in handles.items() if key.startswith(("camera:", "look:"))]
    if cameras:
        add_toggle(server, "Cameras and look directions", cameras, False)
    if scene.profiles:
        with server.gui.add_folder("Profiles"):
            for profile in scene.profiles:
                add_chart(server, profile)


def add_toggle(server: Any, label: str, targets: list[Any], initial: bool) -> None:
    """A checkbox showing or hiding scene nodes."""
    box = server.gui.add_checkbox(label, initial_value=initial)

    @box.on_update
    def _(_event: Any) -> None:
        for handle in targets:
            handle.visible = bool(box.value)


def add_chart(server: Any, draped: DrapedProfile) -> None:
    """A profile's chart: distance (m) against OHRC (red) and NAC (green) heights (m)."""
    profile = draped.profile
    figures = profile.figures()
    heights = np.concatenate([profile.dem_m, profile.reference_m])
    finite = heights[np.isfinite(heights)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    pad = max(0.05 * (high - low), 0.5)
    title = draped.name
    if figures["count"]:
        title += (
            f": RMSE {figures['rmse']:.2f} m, bias {figures['bias']:.2f} m, "
            f"NMAD {figures['nmad']:.2f} m"
        )
    server.gui.add_uplot(
        data=(profile.samples.distance_m, profile.dem_m, profile.reference_m),
        series=(
            {"label": "distance (m)"},
            {"label": "OHRC (m)", "stroke": "#{:02x}{:02x}{:02x}".format(*DEM_RED), "width": 2},
            {
                "label": "NAC (m)",
                "stroke": "#{:02x}{:02x}{:02x}".format(*REFERENCE_GREEN),
                "width": 2,
            },
        ),
        title=title,
        scales={"x": {"time": False}, "y": {"auto": False, "range": (low - pad, high + pad)}},
        axes=({"label": "distance (m)"}, {"label": "height (m)", "size": 64}),
        aspect=1.4,
    )


def aim_camera(server: Any, scene: Scene) -> None:
    """The initial view: from the south-west, above, looking at the DEM's centre."""
    camera = server.initial_camera
    distance = scene.extent_m
    camera.position = (-0.6 * distance, -0.9 * distance, 0.7 * distance)
    camera.look_at = (0.0, 0.0, 0.0)
    camera.near = max(distance / 1e4, 0.01)
    camera.far = max(distance * 100, 1e6)
