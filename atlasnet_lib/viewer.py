"""Interactive 3D views of atlases for JupyterLab, each paired with a static PNG so a saved notebook reads anywhere.

The interactive part is a `k3d <https://github.com/K3D-tools/K3D-jupyter>`_ plot (WebGL, JavaScript shipped inside
the Python package, so it works offline in JupyterLab 4) with ipywidgets 8 controls; the static part is a matplotlib
picture of the same first state, displayed as an ordinary ``image/png`` output (what GitHub and nbviewer show).

- :class:`AtlasViewer` holds one or more shapes (a mesh, a point cloud, a mesh with a colour or scalar per vertex)
  and updates them in place.
- :class:`Explorer` is a viewer driven by one control; the kernel-side callback recomputes the shapes and then
  writes what it did into an echo label, so the echo proves the browser -> kernel -> browser round trip.
- The factories :func:`resolution_explorer`, :func:`interpolation_explorer`, :func:`correspondence_explorer` and
  :func:`toggle_explorer` build the four controls the notebooks use.

No ``ipywidgets.Output`` is used: large displays captured in one make nbclient (and so nbmake) wait for its cell
timeout. Every widget carries a CSS class (``atlas-viewer``, ``atlas-control``, ``atlas-echo``) for the browser test.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from PIL import Image

from .correspondences import position_colors
from .meshing import grid_mesh, patch_colors

# One camera for every picture (atlasnet_lib.viz.camera): the static picture and the k3d view start from the
# project's default view (AZIMUTH, ELEVATION) unless told otherwise.
from .viz import AZIMUTH, ELEVATION, camera_frame, checker_colors, crop, draw_mesh, draw_points, frame, view_direction

__all__ = [
    "Shape",
    "AtlasViewer",
    "Explorer",
    "render_png",
    "to_rgb",
    "side_by_side",
    "screen_right",
    "png_bytes",
    "resolution_explorer",
    "interpolation_explorer",
    "correspondence_explorer",
    "toggle_explorer",
]

GREY = np.array([200, 200, 200], dtype=np.uint8)
DEFAULT_RGB = np.array([90, 140, 210], dtype=np.uint8)


@dataclass
class Shape:
    """One drawable, its arrays converted for k3d (float32 vertices, uint32 faces) and its colours to ``rgb``.

    Args:
        V: vertices [n, 3].
        F: triangles [m, 3], or None: a point cloud.
        colors: one per vertex: RGB(A) uint8, RGB(A) floats in [0, 1], or one scalar per vertex (mapped with
            viridis); None: one default colour (:func:`to_rgb`).
        uvs: [n, 2] texture coordinates, used with a viewer's texture.
        name: the object's name in the k3d plot.
        edges: draw the triangle edges too (so that a change of resolution shows).
    """

    V: np.ndarray
    F: np.ndarray | None = None
    colors: np.ndarray | None = None
    uvs: np.ndarray | None = None
    name: str = ""
    edges: bool = False
    rgb: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.V = np.ascontiguousarray(np.asarray(self.V, dtype=np.float32).reshape(-1, 3))
        if self.F is not None:
            self.F = np.ascontiguousarray(np.asarray(self.F).reshape(-1, 3).astype(np.uint32))
            if len(self.F) and int(self.F.max()) >= len(self.V):
                raise ValueError(f"Shape {self.name!r}: a face indexes vertex {int(self.F.max())} of {len(self.V)}")
        if self.uvs is not None:
            self.uvs = np.ascontiguousarray(np.asarray(self.uvs, dtype=np.float32).reshape(len(self.V), 2))
        self.rgb = to_rgb(self.colors, len(self.V))


def to_rgb(colors, n: int, cmap: str = "viridis") -> np.ndarray:
    """RGB uint8 [n, 3] from None (one default colour), RGB(A) uint8, RGB(A) floats in [0, 1] (clipped), or ``n``
    scalars (mapped with the matplotlib colormap ``cmap`` from their finite minimum to maximum; a non-finite
    scalar takes the colormap's low end). ``ValueError`` for any other shape."""
    if colors is None:
        return np.tile(DEFAULT_RGB, (n, 1))
    c = np.asarray(colors)
    if c.ndim == 1:
        if len(c) != n:
            raise ValueError(f"{len(c)} scalars for {n} vertices")
        # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
        import matplotlib

        finite = np.isfinite(c)
        lo, hi = (float(c[finite].min()), float(c[finite].max())) if finite.any() else (0.0, 1.0)
        t = np.where(finite, (c - lo) / (hi - lo if hi > lo else 1.0), 0.0)
        return (matplotlib.colormaps[cmap](t)[:, :3] * 255).round().astype(np.uint8)
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
        raise ValueError(f"colours of shape {c.shape} for {n} vertices: want [n], [n, 3] or [n, 4]")
    if np.issubdtype(c.dtype, np.floating):
        c = (np.clip(c, 0.0, 1.0) * 255).round()
    return np.ascontiguousarray(c[:, :3].astype(np.uint8))


def packed(rgb: np.ndarray) -> np.ndarray:
    """k3d's colour format: one 0xRRGGBB uint32 per vertex."""
    rgb = rgb.astype(np.uint32)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


def side_by_side(shapes: Sequence[Shape], gap: float = 0.15, direction=(1.0, 0.0, 0.0)) -> list[Shape]:
    """Copies of ``shapes`` translated along ``direction`` (default x) so that their extents along it sit in a
    row, ``gap`` apart."""
    d = np.asarray(direction, np.float64)
    d = d / max(np.linalg.norm(d), 1e-12)
    out, x = [], 0.0
    for s in shapes:
        proj = s.V.astype(np.float64) @ d
        shift = (d * (x - proj.min())).astype(np.float32)
        out.append(Shape(s.V + shift, s.F, s.rgb, s.uvs, s.name, s.edges))
        x += float(proj.max() - proj.min()) + gap
    return out


def screen_right(azimuth: float = AZIMUTH, elevation: float = ELEVATION) -> np.ndarray:
    """The horizontal direction that points right on screen for the view (azimuth, elevation), in data
    coordinates."""
    return camera_frame(azimuth, elevation)[2]


def png_bytes(image) -> bytes:
    """PNG bytes from PNG bytes, a PIL image or an [h, w, 3] uint8 array (e.g.
    ``atlasnet_lib.parameterization.checker_texture()``)."""
    if isinstance(image, (bytes, bytearray)):
        return bytes(image)

    img = image if isinstance(image, Image.Image) else Image.fromarray(np.asarray(image, dtype=np.uint8))
    buf = io.BytesIO()
    img.convert("RGB").save(buf, format="PNG")
    return buf.getvalue()


def _bounds(shapes: Sequence[Shape]) -> tuple[np.ndarray, float]:
    V = np.concatenate([s.V for s in shapes]) if shapes else np.zeros((1, 3), np.float32)
    lo, hi = V.min(0).astype(np.float64), V.max(0).astype(np.float64)
    return (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)


def render_png(
    shapes: Shape | Sequence[Shape],
    title: str | None = None,
    *,
    size: tuple[float, float] = (6.0, 4.0),
    dpi: int = 140,
    texture_squares: int | None = None,
    max_faces: int = 100_000,
    point_size: float = 1.0,
    azimuth: float = AZIMUTH,
    elevation: float = ELEVATION,
) -> bytes:
    """A static picture of ``shapes`` from the view (azimuth, elevation), as PNG bytes trimmed to the content
    (matplotlib through :mod:`atlasnet_lib.viz.mpl`, no pyplot figure is left open).

    Args:
        shapes: a :class:`Shape` or several; meshes are flat-shaded per face, point clouds scattered.
        title: a line set above the picture, or None.
        size: the figure's size, in inches.
        dpi: its resolution.
        texture_squares: with it, meshes with ``uvs`` take the checker colour (this many squares per side) of
            each face's UV centroid.
        max_faces: a mesh with more faces is drawn with a fixed random subset of this many (matplotlib draws
            every triangle).
        point_size: marker area of point clouds (matplotlib's ``s``).
        azimuth, elevation: the view, in degrees.
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    shapes = [shapes] if isinstance(shapes, Shape) else list(shapes)
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    for s in shapes:
        if s.F is None or len(s.F) == 0:
            draw_points(ax, s.V, s.rgb, point_size, azimuth, elevation)
            continue
        F = s.F.astype(np.int64)
        if len(F) > max_faces:  # matplotlib draws every triangle
            F = F[np.random.default_rng(0).choice(len(F), max_faces, replace=False)]
        if texture_squares and s.uvs is not None:
            colors = dict(face_colors=checker_colors(s.uvs[F].mean(1), texture_squares))
        else:
            colors = dict(vertex_colors=s.rgb)
        draw_mesh(ax, s.V, F, edges=s.edges, azimuth=azimuth, elevation=elevation, **colors)
    # nothing is cut off; the white margin is trimmed below
    frame(ax, np.concatenate([s.V for s in shapes]), zoom=1.0)
    fig.subplots_adjust(0, 0, 1, 1)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    picture = _trim(buf.getvalue())
    return _with_title(picture, title, dpi) if title else picture


def _with_title(png: bytes, title: str, dpi: int) -> bytes:
    """``png`` with ``title`` set above it (drawn apart, so the 3D axes' empty top does not push it away)."""
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    body = Image.open(io.BytesIO(png)).convert("RGB")
    fig = Figure(figsize=(16.0, 0.3), dpi=dpi)
    FigureCanvasAgg(fig)
    fig.text(0.5, 0.5, title, ha="center", va="center", fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    head = Image.open(io.BytesIO(_trim(buf.getvalue(), margin=4))).convert("RGB")
    out = Image.new("RGB", (max(body.width, head.width), body.height + head.height), "white")
    out.paste(head, ((out.width - head.width) // 2, 0))
    out.paste(body, ((out.width - body.width) // 2, head.height))
    buf = io.BytesIO()
    out.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def _trim(png: bytes, margin: int = 6) -> bytes:
    """The PNG cropped to its non-white content plus ``margin`` pixels."""
    buf = io.BytesIO()
    Image.fromarray(crop(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), margin)).save(
        buf, format="PNG", optimize=True
    )
    return buf.getvalue()


class AtlasViewer:
    """A k3d plot of one or more :class:`Shape` s, updated in place by :meth:`update`; displayed, it shows its
    static PNG then the plot (:meth:`show`).

    Args:
        shapes: a :class:`Shape` or several (at least one).
        height: the plot's height, in pixels.
        texture: an image (PNG bytes, PIL image or array) applied with each shape's ``uvs`` to every mesh that has
            UVs, repeated outside [0, 1]: e.g. ``parameterization.checker_texture(256, 8)``, whose squares per side
            the static picture redraws (the attribute ``texture_squares``, default 8).
        point_size: ball diameter for point clouds, in data units (default: 1/150 of each cloud's diagonal).
        background: the background colour, 0xRRGGBB.
        azimuth, elevation: the initial view, in degrees as everywhere in the project
            (:mod:`atlasnet_lib.viz.camera`; the static picture uses the same).
    """

    def __init__(
        self,
        shapes: Shape | Sequence[Shape],
        height: int = 420,
        texture: bytes | None = None,
        point_size: float | None = None,
        background: int = 0xFFFFFF,
        azimuth: float = AZIMUTH,
        elevation: float = ELEVATION,
    ):
        # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
        import k3d

        shapes = [shapes] if isinstance(shapes, Shape) else list(shapes)
        if not shapes:
            raise ValueError("AtlasViewer needs at least one shape")
        self.texture = None if texture is None else png_bytes(texture)
        self.point_size = point_size
        self.azimuth, self.elevation = azimuth, elevation
        self.aspect = 2.0 if height >= 300 else 1.5
        self.texture_squares = 8
        # camera_up_axis="y": the data are Y up (ShapeNet); the camera is placed, not auto-fitted, so that the view
        # does not jump while a slider moves and starts where the static picture looks from.
        self.plot = k3d.plot(
            height=height,
            grid_visible=False,
            menu_visibility=False,
            camera_auto_fit=False,
            camera_up_axis="y",
            background_color=background,
            axes_helper=0.0,
            snapshot_type="full",
        )
        self.objects: list = []
        self.wires: list = []
        self.shapes: list[Shape] = []
        self._set(shapes)
        self.reset_camera()

    def _object(self, s: Shape):
        """The k3d drawable of ``s`` and, with ``s.edges``, a wireframe twin (else None)."""
        # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
        import k3d

        if s.F is None:
            size = self.point_size or _bounds([s])[1] * 2 / 150
            return k3d.points(s.V, colors=packed(s.rgb), point_size=size, shader="flat", name=s.name or None), None
        kwargs = {}
        if self.texture is not None and s.uvs is not None:
            kwargs = dict(texture=self.texture, texture_file_format="png", uvs=s.uvs, texture_wrap="repeat")
        else:
            kwargs = dict(colors=packed(s.rgb))
        mesh = k3d.mesh(s.V, s.F, flat_shading=False, side="double", name=s.name or None, **kwargs)
        wire = k3d.mesh(s.V, s.F, wireframe=True, color=0x303030, opacity=0.3, name=None) if s.edges else None
        return mesh, wire

    def _set(self, shapes: list[Shape]):
        for obj in self.objects + [w for w in self.wires if w is not None]:
            self.plot -= obj
        made = [self._object(s) for s in shapes]
        self.objects = [m for m, _ in made]
        self.wires = [w for _, w in made]
        for obj in self.objects + [w for w in self.wires if w is not None]:
            self.plot += obj
        self.shapes = shapes

    @staticmethod
    def _set_geometry(obj, V: np.ndarray, F: np.ndarray):
        # k3d applies the traits one by one: the indices must never reach past the vertices shown.
        with obj.hold_sync():
            if len(V) < len(obj.vertices):
                obj.indices = F
                obj.vertices = V
            else:
                obj.vertices = V
                obj.indices = F

    def reset_camera(self, azimuth: float | None = None, elevation: float | None = None):
        """Place the k3d camera at the view (azimuth, elevation), default the viewer's, framing all shapes."""
        azimuth = self.azimuth if azimuth is None else azimuth
        elevation = self.elevation if elevation is None else elevation
        center, _ = _bounds(self.shapes)
        back = view_direction(azimuth, elevation)  # from the target towards the camera
        _, _, right, up = camera_frame(azimuth, elevation)
        P = np.concatenate([s.V[:: max(1, len(s.V) // 20_000)] for s in self.shapes]).astype(np.float64) - center
        half_w, half_h = np.abs(P @ right).max(), np.abs(P @ up).max()
        near = max(float((P @ back).max()), 0.0)
        tan = math.tan(math.radians(self.plot.camera_fov / 2))
        # The plot is about twice as wide as high in a JupyterLab notebook (height 420 px by default).
        distance = near + 1.08 * max(half_h / tan, half_w / (tan * self.aspect), 1e-3)
        eye = center + back * distance
        self.plot.camera = [*eye.tolist(), *center.tolist(), *up.tolist()]

    def update(self, shapes: Shape | Sequence[Shape]):
        """Show ``shapes`` instead: objects of the same kind are updated in place (one message each), others are
        replaced."""
        shapes = [shapes] if isinstance(shapes, Shape) else list(shapes)
        same_kinds = len(shapes) == len(self.shapes) and all(
            (a.F is None) == (b.F is None) and (a.uvs is None) == (b.uvs is None) and a.edges == b.edges
            for a, b in zip(shapes, self.shapes)
        )
        if not same_kinds:
            self._set(shapes)
            return
        for obj, wire, s in zip(self.objects, self.wires, shapes):
            if s.F is None:
                with obj.hold_sync():
                    obj.positions = s.V
                    obj.colors = packed(s.rgb)
                continue
            self._set_geometry(obj, s.V, s.F)  # first: k3d checks per-vertex arrays against the vertices
            if self.texture is not None and s.uvs is not None:
                obj.uvs = s.uvs
            else:
                obj.colors = packed(s.rgb)
            if wire is not None:
                self._set_geometry(wire, s.V, s.F)
        self.shapes = shapes

    def png(self, title: str | None = None, **kwargs) -> bytes:
        """The static picture of the current shapes (see :func:`render_png`)."""
        if self.texture is not None:
            kwargs.setdefault("texture_squares", self.texture_squares)
        kwargs.setdefault("azimuth", self.azimuth)
        kwargs.setdefault("elevation", self.elevation)
        return render_png(self.shapes, title, **kwargs)

    def show(self, title: str | None = None):
        """Display the static PNG, then the interactive plot."""
        # imported here, not at the top: IPython is needed in a notebook only
        from IPython.display import Image, display

        display(Image(data=self.png(title)))
        display_widget(self.plot, "3D view")

    def _ipython_display_(self):
        self.show()


WIDGET_HINT = "(interactive {what}: run this cell in JupyterLab; the picture above is its first state)"


def display_widget(widget, what: str = "view") -> None:
    """Display an ipywidget whose plain-text stand-in -- what a saved notebook shows without a kernel, e.g. on
    GitHub -- is a one-line hint instead of the widget's repr ("VBox(children=(...")."""
    # imported here, not at the top: IPython is needed in a notebook only
    from IPython.display import display

    bundle = widget._repr_mimebundle_()
    bundle = bundle[0] if isinstance(bundle, tuple) else bundle
    display({**bundle, "text/plain": WIDGET_HINT.format(what=what)}, raw=True)


def _readout(control) -> str:
    """The text the browser shows in a control's readout, for the echo (ipywidgets formats it with d3-format)."""
    # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
    import ipywidgets as widgets

    if isinstance(control, (widgets.SelectionSlider, widgets.ToggleButtons, widgets.Dropdown)):
        return str(control._options_labels[control.index]) if control.index is not None else ""
    if isinstance(control, widgets.FloatSlider):
        fmt = control.readout_format.lstrip(",")
        return format(control.value, fmt)
    return str(control.value)


class Explorer:
    """An :class:`AtlasViewer` driven by one ipywidgets control (slider, toggle or dropdown).

    After each change the echo label reads ``"<description> = <readout>: <sentence>"`` -- written by the kernel
    once the new shapes were sent, so seeing it in the browser proves the round trip. An exception in
    ``compute`` is written to the echo (class ``atlas-error``) instead of being lost in the log. ``widget`` is the
    whole box (control, echo, plot); displayed, the explorer shows its static PNG then the widget (:meth:`show`).

    Args:
        control: the ipywidgets control; its ``description`` starts the echo.
        compute: ``compute(value)`` -> (a :class:`Shape` or several, a sentence saying what was computed).
        title: the static picture's title, or None.
        extra: further widgets shown beside the control.
        height, texture, point_size, azimuth, elevation: as :class:`AtlasViewer`.
        texture_squares: checker squares per side of ``texture``, redrawn by the static picture.
        static_size: the static picture's (width, height), in inches (default: 2.4 wide per static value by 3.2
            high; without static values 6 x 4).
        static_values: control values whose states (one shape each) the static picture shows in a row; empty:
            the first state alone.
    """

    def __init__(
        self,
        control,
        compute: Callable[[object], tuple[Sequence[Shape] | Shape, str]],
        title: str | None = None,
        *,
        extra: Sequence = (),
        height: int = 420,
        texture: bytes | None = None,
        texture_squares: int = 8,
        point_size: float | None = None,
        azimuth: float = AZIMUTH,
        elevation: float = ELEVATION,
        static_size: tuple[float, float] | None = None,
        static_values: Sequence = (),
    ):
        # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
        import ipywidgets as widgets

        self.control, self.compute, self.title = control, compute, title
        self.static_values = list(static_values)
        self.static_size = static_size or ((2.4 * len(self.static_values), 3.2) if self.static_values else (6.0, 4.0))
        shapes, sentence = compute(control.value)
        self.viewer = AtlasViewer(
            shapes, height=height, texture=texture, point_size=point_size, azimuth=azimuth, elevation=elevation
        )
        self.viewer.texture_squares = texture_squares
        self.echo = widgets.Label(self._echo_text(sentence))
        control.add_class("atlas-control")
        self.echo.add_class("atlas-echo")
        self.widget = widgets.VBox([widgets.HBox([control, *extra]), self.echo, self.viewer.plot])
        self.widget.add_class("atlas-viewer")
        self.updates = 0
        control.observe(self._changed, names="value")

    def _echo_text(self, sentence: str) -> str:
        return f"{self.control.description} = {_readout(self.control)}: {sentence}"

    def _changed(self, change=None):
        try:
            shapes, sentence = self.compute(self.control.value)
            self.viewer.update(shapes)
        except Exception as exc:  # shown where the reader looks, not in JupyterLab's log console
            self.echo.add_class("atlas-error")
            self.echo.value = f"error: {type(exc).__name__}: {exc}"
            raise
        self.updates += 1
        self.echo.remove_class("atlas-error")
        self.echo.value = self._echo_text(sentence)

    def png(self) -> bytes:
        """The static picture: the first state, or with ``static_values`` the states for those control values in a
        row (each must be a single shape), titled with the values."""
        if not self.static_values:
            return self.viewer.png(self.title, size=self.static_size)
        row = []
        for value in self.static_values:
            shapes = self.compute(value)[0]
            shapes = [shapes] if isinstance(shapes, Shape) else list(shapes)
            if len(shapes) != 1:
                raise ValueError("static_values needs a single shape per state")
            row.append(shapes[0])
        labels = [
            format(v, ".2f") if isinstance(v, float) else f"{v:,}" if isinstance(v, int) else str(v)
            for v in self.static_values
        ]
        title = f"{self.title + ': ' if self.title else ''}{self.control.description} = {', '.join(labels)}"
        kwargs = {"texture_squares": self.viewer.texture_squares} if self.viewer.texture is not None else {}
        laid = side_by_side(row, direction=screen_right(self.viewer.azimuth, self.viewer.elevation))
        return render_png(
            laid, title, size=self.static_size, azimuth=self.viewer.azimuth, elevation=self.viewer.elevation, **kwargs
        )

    def show(self):
        """Display the static PNG of the first state (what a saved notebook shows without a kernel), then the
        interactive widget."""
        # imported here, not at the top: IPython is needed in a notebook only
        from IPython.display import Image, display

        display(Image(data=self.png()))
        display_widget(self.widget, "explorer")

    def _ipython_display_(self):
        self.show()


def _slider_options(values: Sequence[int]) -> list[tuple[str, int]]:
    return [(f"{int(v):,}", int(v)) for v in values]


def resolution_explorer(
    generate: Callable,
    template: str,
    n_patches: int,
    *,
    values: Sequence[int] = (100, 625, 2_500, 10_000, 22_500, 40_000),
    start: int = 2_500,
    mesh: tuple[np.ndarray, np.ndarray] | None = None,
    points: bool = False,
    edges: bool = True,
    title: str | None = None,
    **kwargs,
) -> Explorer:
    """Re-sample the same atlas on a regular template grid of each size in ``values``, picked by a slider: the
    paper's "any resolution" claim. Coloured by patch.

    Args:
        generate: template samples [1, K, P, d] -> points [1, K, P, 3], e.g. ``lambda s: model.decode(z, s)``.
        template: ``"square"``, ``"sphere"`` or ``"mesh"`` (:func:`atlasnet_lib.meshing.grid_mesh`).
        n_patches: K.
        values: the slider's vertex counts.
        start: the first state (the nearest of ``values``).
        mesh: the template (V, F) when ``template`` is ``"mesh"``.
        points: show the vertices only.
        edges: draw the triangle edges (a smooth surface looks the same at every resolution otherwise).
        title: the static picture's title (default: ``"<K>-patch atlas"``).
        **kwargs: :class:`Explorer`'s keyword arguments; ``static_values`` defaults to the smallest, the start and
            the largest up to 40,000 vertices.
    """
    # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
    import ipywidgets as widgets

    options = _slider_options(values)
    start = min((v for _, v in options), key=lambda v: abs(v - start))
    slider = widgets.SelectionSlider(
        options=options,
        value=start,
        description="vertices",
        continuous_update=False,
        layout=widgets.Layout(width="420px"),
    )

    def compute(n):
        V, F, ids = grid_mesh(generate, template, n_patches, n, mesh=mesh)
        shape = Shape(V, None if points else F, patch_colors(ids), edges=edges and not points)
        what = "points" if points else f"vertices, {len(F):,} triangles"
        return shape, f"{len(V):,} {what}, {n_patches} patch{'es' if n_patches > 1 else ''}"

    if "static_values" not in kwargs:
        vals = [v for _, v in options]
        # The finest state drawn in the picture stays <= 40,000 vertices: matplotlib draws every triangle.
        kwargs["static_values"] = sorted({vals[0], start, max([v for v in vals if v <= 40_000] or [vals[0]])})
    return Explorer(slider, compute, title or f"{n_patches}-patch atlas", **kwargs)


def interpolation_explorer(
    model,
    z_a,
    z_b,
    n_points: int = 2_500,
    names: tuple[str, str] = ("A", "B"),
    steps: int = 10,
    title: str | None = None,
    **kwargs,
) -> Explorer:
    """The AtlasNet ``model``'s mesh (:meth:`AtlasNet.generate_mesh`) of the latent code ``(1 - t) z_a + t z_b``
    for t in [0, 1], picked by a slider and coloured by patch: the paper's latent-space interpolation.

    Args:
        model: the AtlasNet network, in eval mode.
        z_a, z_b: the two latent codes, [L] or [1, L].
        n_points: vertices of each mesh, at least.
        names: what the echo and title call the two ends.
        steps: slider steps from 0 to 1.
        title: the static picture's title (default: ``"<A> (t = 0) to <B> (t = 1)"``).
        **kwargs: :class:`Explorer`'s keyword arguments; ``static_values`` defaults to t = 0, 0.25, ..., 1.
    """
    # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
    import ipywidgets as widgets

    z_a = torch.as_tensor(z_a).detach().reshape(1, -1).float()
    z_b = torch.as_tensor(z_b).detach().reshape(1, -1).float()
    slider = widgets.FloatSlider(
        value=0.0,
        min=0.0,
        max=1.0,
        step=1.0 / steps,
        description="t",
        readout_format=".2f",
        continuous_update=False,
        layout=widgets.Layout(width="420px"),
    )

    def compute(t):
        mesh = model.generate_mesh((1.0 - t) * z_a + t * z_b, n_points)
        return (
            Shape(mesh.vertices, mesh.faces, patch_colors(mesh.patch_ids)),
            f"{1 - t:.0%} {names[0]} + {t:.0%} {names[1]}, {len(mesh.vertices):,} vertices",
        )

    kwargs.setdefault("static_values", [0.0, 0.25, 0.5, 0.75, 1.0])
    return Explorer(slider, compute, title or f"{names[0]} (t = 0) to {names[1]} (t = 1)", **kwargs)


def correspondence_explorer(
    shapes: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    reference: str | None = None,
    colors=None,
    gap: float = 0.15,
    title: str | None = None,
    **kwargs,
) -> Explorer:
    """Several shapes decoded from the *same* template grid, shown in a row, all painted with one colour per
    template grid vertex -- the paper's colour transfer through the atlas. The slider picks one patch: it keeps its
    colours on every shape and the rest turns grey, so corresponding regions can be followed from shape to shape.

    Args:
        shapes: ``name -> (V [n, 3], F [m, 3], patch ids [n])``, e.g. the fields of ``AtlasNet.generate_mesh``'s
            mesh; the same ``n`` and vertex order for every shape.
        reference: the shape whose patch ids the slider uses and whose positions colour the others (default: the
            first).
        colors: one colour per grid vertex (e.g. from ``correspondences.transfer_colors``); default: the
            reference's ``position_colors(V, "position")``.
        gap: the space between shapes in the row, in data units.
        title: the static picture's title (default: the names).
        **kwargs: :class:`Explorer`'s keyword arguments.
    """
    # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
    import ipywidgets as widgets

    names = list(shapes)
    if not names:
        raise ValueError("correspondence_explorer needs at least one shape")
    reference = reference or names[0]
    n = len(shapes[reference][0])
    for name in names:
        if len(shapes[name][0]) != n:
            raise ValueError(
                f"{name!r} has {len(shapes[name][0])} vertices, the reference {n}: the shapes must "
                "come from the same template grid"
            )
    if colors is None:
        colors = position_colors(np.asarray(shapes[reference][0], np.float64), "position")
    colors = to_rgb(colors, n)
    ids = np.asarray(shapes[reference][2])
    K = int(ids.max()) + 1
    laid = side_by_side(
        [Shape(shapes[k][0], shapes[k][1], colors, name=k) for k in names],
        gap,
        screen_right(kwargs.get("azimuth", AZIMUTH), kwargs.get("elevation", ELEVATION)),
    )
    kwargs.setdefault("static_size", (3.0 * len(names), 3.5))
    slider = widgets.SelectionSlider(
        options=["all"] + [str(k) for k in range(1, K + 1)],
        value="all",
        description="patch",
        continuous_update=False,
        layout=widgets.Layout(width="420px"),
    )

    def compute(choice):
        if choice == "all":
            return laid, f"colours of {reference} carried by the atlas to {len(names)} shapes"
        keep = ids == int(choice) - 1
        rgb = np.where(keep[:, None], colors, GREY)
        return (
            [Shape(s.V, s.F, rgb, name=s.name) for s in laid],
            f"patch {choice} of {K} ({int(keep.sum()):,} vertices) on {len(names)} shapes",
        )

    return Explorer(slider, compute, title or " / ".join(names), **kwargs)


def toggle_explorer(
    states: Mapping[str, Shape | Sequence[Shape]],
    texture=None,
    texture_squares: int = 8,
    notes: Mapping[str, str] | None = None,
    title: str | None = None,
    **kwargs,
) -> Explorer:
    """Switch between named states of the same scene (e.g. a parameterization before and after optimisation),
    with toggle buttons.

    Args:
        states: ``name -> a Shape or several`` (at least two states).
        texture: an image with ``texture_squares`` checker squares per side (e.g.
            ``parameterization.checker_texture(256, 8)``) that textures meshes with ``uvs``, or None.
        texture_squares: its squares per side.
        notes: ``notes[name]`` is the echo's sentence for that state (default: the name).
        title: the static picture's title, or None.
        **kwargs: :class:`Explorer`'s keyword arguments; ``static_values`` defaults to every state when each is a
            single shape.
    """
    # imported here, not at the top: the widget stack is slow to import, and needed in a notebook only
    import ipywidgets as widgets

    names = list(states)
    if len(names) < 2:
        raise ValueError("toggle_explorer needs at least two states")
    notes = dict(notes or {})
    toggle = widgets.ToggleButtons(options=names, value=names[0], description="view")

    def compute(name):
        return states[name], notes.get(name, name)

    if all(isinstance(v, Shape) for v in states.values()):
        kwargs.setdefault("static_values", names)
    return Explorer(toggle, compute, title, texture=texture, texture_squares=texture_squares, **kwargs)
