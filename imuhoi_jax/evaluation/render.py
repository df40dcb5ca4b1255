"""Quick-look renders of a sequence: matplotlib 3D stick figure (SMPL-24 bones) + the object's
wireframe posed by ``obj_pos`` / ``obj_rot``, the floor grid and a support top under a raised
resting object. A hand joint is drawn red while that hand is in contact (``contact``), feet green
while in ``foot_contact``.

* ``render_contact_sheet(seq, path, n_frames=8)``: a PNG of n frames side by side.
* ``render_gif(seq, path, pred=None, fps=10, stride=3)``: an animated GIF; with ``pred`` (a
  prediction: ``joints`` (T, 24, 3) or ``pose``+``root``, optional ``obj_pos``/``obj_rot``,
  ``contact_prob``) ground truth and prediction side by side.

``seq`` / ``pred`` may be an ``imuhoi_jax.io.data.Sequence`` or any mapping / object with the DESIGN
section 2 field names. matplotlib is imported inside the functions, with the Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.motion.objects import OBJECTS, wireframe_edges

_BONES = [(j, p) for j, p in enumerate(body.SMPL_PARENTS) if p >= 0]
_LEFT = {1, 4, 7, 10, 13, 16, 18, 20, 22}
_RIGHT = {2, 5, 8, 11, 14, 17, 19, 21, 23}


def _field(seq, key, default=None):
    if isinstance(seq, dict):
        v = seq.get(key, default)
    elif hasattr(seq, "get") and not hasattr(seq, key):
        try:
            v = seq.get(key, default)
        except TypeError:
            v = getattr(seq, key, default)
    else:
        v = getattr(seq, key, default)
    if v is None:
        return default
    if isinstance(v, np.ndarray) and v.dtype.kind in "US" and v.ndim == 0:
        return str(v)
    return v


def _as_view(seq, what="sequence") -> dict:
    """Extract what the renderer needs: joints (T, 24, 3) [required], object pose, contacts."""
    joints = _field(seq, "joints")
    if joints is None:
        pose, root = _field(seq, "pose"), _field(seq, "root")
        if pose is None or root is None:
            raise ValueError(f"render: the {what} needs `joints` (T, 24, 3) or `pose` + `root` to draw the body")
        offsets = _field(seq, "offsets")
        offsets = body.default_offsets() if offsets is None else np.asarray(offsets)
        from imuhoi_jax.motion.synth_motion import fk

        _, joints = fk(np.asarray(offsets, np.float64), np.asarray(pose, np.float64), np.asarray(root, np.float64))
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (24, 3):
        raise ValueError(f"render: the {what}'s `joints` must be (T, 24, 3), found {joints.shape}")
    T = joints.shape[0]
    v = {"joints": joints, "T": T}
    obj_pos, obj_rot = _field(seq, "obj_pos"), _field(seq, "obj_rot")
    if obj_pos is not None:
        obj_pos = np.asarray(obj_pos, np.float64)
        if obj_pos.shape != (T, 3):
            raise ValueError(f"render: the {what}'s `obj_pos` must be ({T}, 3), found {obj_pos.shape}")
        if obj_rot is None:
            obj_rot = np.tile(np.eye(3), (T, 1, 1))
        obj_rot = np.asarray(obj_rot, np.float64)
        if obj_rot.shape != (T, 3, 3):
            raise ValueError(f"render: the {what}'s `obj_rot` must be ({T}, 3, 3), found {obj_rot.shape}")
    v["obj_pos"], v["obj_rot"] = obj_pos, obj_rot
    contact = _field(seq, "contact")
    if contact is None and _field(seq, "contact_prob") is not None:
        contact = np.asarray(_field(seq, "contact_prob")) > 0.5
    v["contact"] = None if contact is None else np.asarray(contact, bool).reshape(T, 2)
    fc = _field(seq, "foot_contact")
    if fc is None and _field(seq, "foot_contact_prob") is not None:
        fc = np.asarray(_field(seq, "foot_contact_prob")) > 0.5
    v["foot_contact"] = None if fc is None else np.asarray(fc, bool).reshape(T, 2)
    name = _field(seq, "object")
    v["object"] = str(name) if name is not None else None
    v["activity"] = str(_field(seq, "activity", "") or "")
    return v


def _object_segments(view, t):
    """World-frame wireframe segments of the object at frame t, or None. -> (E, 2, 3)."""
    if view["obj_pos"] is None:
        return None
    name = view["object"]
    R, p = view["obj_rot"][t], view["obj_pos"][t]
    if name in OBJECTS:
        spec = OBJECTS[name]
        segs = wireframe_edges(name) - spec.ref_point
    else:  # unknown object: a 10 cm cube around the reference point
        h = 0.05
        c = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
        segs = np.array([(c[i], c[j]) for i in range(8) for j in range(i + 1, 8)
                         if np.sum(np.abs(c[i] - c[j]) > 1e-9) == 1])  # fmt: skip
    return np.einsum("ij,esj->esi", R, segs) + p


def _support_top(view, t):
    """(height, centre xz, half size) of a support patch under a raised resting object, or None."""
    name = view["object"]
    if view["obj_pos"] is None or name not in OBJECTS:
        return None
    spec = OBJECTS[name]
    R, p = view["obj_rot"][t], view["obj_pos"][t]
    c = p - R @ spec.ref_point
    if abs(R[1, 1]) < 0.999:  # not upright: held, not resting
        return None
    if view["contact"] is not None and view["contact"][t].any():
        return None
    lo, hi = max(t - 1, 0), min(t + 1, view["T"] - 1)
    if np.abs(view["obj_pos"][hi] - view["obj_pos"][lo]).max() > 1e-4:  # moving
        return None
    h = c[1] - spec.bottom
    if h < 0.05:
        return None
    return h, c[[0, 2]], spec.size_hint + 0.15


class _Scene:
    """Artists on one 3D axis, created once and updated per frame (fast GIFs)."""

    def __init__(self, ax, view, color="#1f4e9c", grid_box=None):
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        self.ax, self.view = ax, view
        main = color == "#1f4e9c"
        cols = []
        for j, _ in _BONES:
            if main:
                cols.append("#c0392b" if j in _RIGHT else "#2874a6" if j in _LEFT else color)
            else:
                cols.append("#e67e22" if j in _RIGHT else color)
        ax.set_axis_off()  # the floor grid below is the only reference drawn
        ax.view_init(elev=18, azim=-60)
        # floor grid over the whole motion (0.5 m)
        lo, hi = grid_box
        gx = np.arange(np.floor(lo[0] * 2) / 2, hi[0] + 0.5, 0.5)
        gz = np.arange(np.floor(lo[1] * 2) / 2, hi[1] + 0.5, 0.5)
        segs = [[(x, gz[0], 0), (x, gz[-1], 0)] for x in gx] + [[(gx[0], z, 0), (gx[-1], z, 0)] for z in gz]
        ax.add_collection3d(Line3DCollection(segs, colors="#cccccc", linewidths=0.5), autolim=False)
        self.bones = Line3DCollection([], colors=cols, linewidths=2.0)
        ax.add_collection3d(self.bones, autolim=False)
        self.obj = Line3DCollection([], colors="#7f8c8d", linewidths=1.0)
        ax.add_collection3d(self.obj, autolim=False)
        self.sup = Line3DCollection([], colors="#8e6e53", linewidths=1.0)
        ax.add_collection3d(self.sup, autolim=False)
        (self.head,) = ax.plot([], [], [], "o", color=color, ms=6)
        self.hands = [ax.plot([], [], [], "o", color="#555555", ms=3.5, zorder=5)[0] for _ in range(2)]
        self.feet = [ax.plot([], [], [], "o", color="#27ae60", ms=3.5)[0] for _ in range(2)]
        self.title = ax.set_title("", fontsize=8)

    @staticmethod
    def _p(a):  # world (x, y, z) -> plot (x, z, y): world Y is drawn vertical
        a = np.asarray(a)
        return a[..., [0, 2, 1]]

    def update(self, t, mid, half, title=""):
        ax, v, P = self.ax, self.view, self._p
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[2] - half, mid[2] + half)
        top = max(1.8 * half, 2.0)
        ax.set_zlim(-0.1, top)
        ax.set_box_aspect((1, 1, (top + 0.1) / (2 * half)), zoom=1.25)
        J = v["joints"][t]
        self.bones.set_segments([P(np.stack([J[p], J[j]])) for j, p in _BONES])
        self.head.set_data_3d(*P(J[[15]]).T)
        for k, hj in enumerate((20, 21)):
            on = v["contact"] is not None and bool(v["contact"][t, k])
            self.hands[k].set_data_3d(*P(J[[hj]]).T)
            self.hands[k].set_color("#e31a1c" if on else "#555555")
            self.hands[k].set_markersize(8 if on else 3.5)
        for k, fj in enumerate((10, 11)):
            on = v["foot_contact"] is not None and bool(v["foot_contact"][t, k])
            self.feet[k].set_data_3d(*(P(J[[fj]]).T if on else ([], [], [])))
        segs = _object_segments(v, t)
        held = v["contact"] is not None and bool(v["contact"][t].any())
        self.obj.set_segments([] if segs is None else list(P(segs)))
        self.obj.set_color("#d35400" if held else "#7f8c8d")
        sup = _support_top(v, t)
        if sup is None:
            self.sup.set_segments([])
        else:
            hgt, c, r = sup
            cs = [(c[0] - r, c[1] - r), (c[0] + r, c[1] - r), (c[0] + r, c[1] + r), (c[0] - r, c[1] + r)]
            sg = [[(*cs[i], hgt), (*cs[(i + 1) % 4], hgt)] for i in range(4)] + [[(*q, 0.0), (*q, hgt)] for q in cs]
            self.sup.set_segments(sg)
        self.title.set_text(title)


def _grid_box(views, pad=1.5):
    pts = [v["joints"][:, 0, [0, 2]] for v in views] + [v["obj_pos"][:, [0, 2]] for v in views if v["obj_pos"] is not None]
    pts = np.concatenate(pts, 0)
    pts = pts[np.all(np.isfinite(pts), -1)]
    return pts.min(0) - pad, pts.max(0) + pad


def render_contact_sheet(seq, path, n_frames: int = 8, pred=None, size=(2.2, 2.6), dpi: int = 80,
                         title: str | None = None, frames=None):
    """Write a PNG with ``n_frames`` evenly spaced frames of ``seq`` (or the given ``frames``
    indices) side by side; with ``pred``, a second row shows the prediction at the same frames.
    Image size: (n_frames * size[0] * dpi, rows * size[1] * dpi) pixels. -> path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    view = _as_view(seq)
    views = [view] + ([_pred_view(pred, view)] if pred is not None else [])
    if frames is not None:
        idx = np.asarray(frames, int).reshape(-1)
        if len(idx) == 0 or idx.min() < 0 or idx.max() >= view["T"]:
            raise ValueError(f"render_contact_sheet: frames must be indices in [0, {view['T']}), found {list(idx)}")
        n_frames = len(idx)
    elif n_frames < 1:
        raise ValueError(f"render_contact_sheet: n_frames must be >= 1, found {n_frames}")
    else:
        idx = np.linspace(0, view["T"] - 1, n_frames).round().astype(int)
    rows = len(views)
    fig = plt.figure(figsize=(size[0] * n_frames, size[1] * rows), dpi=dpi)
    box = _grid_box(views, pad=1.2)
    for r, v in enumerate(views):
        for k, t in enumerate(idx):
            ax = fig.add_subplot(rows, n_frames, r * n_frames + k + 1, projection="3d")
            mid = view["joints"][t, 0].copy()
            if view["obj_pos"] is not None:
                mid = 0.5 * (mid + view["obj_pos"][t])
            c = ""
            if v["contact"] is not None:
                c = " " + "".join(n for n, on in zip("LR", v["contact"][t]) if on)
            label = ("pred " if r == 1 else "") + f"t={t}{c}"
            _Scene(ax, v, "#1f4e9c" if r == 0 else "#6c3483", box).update(t, mid, 1.0, label)
    head = title if title is not None else f"{view['object'] or ''} {view['activity']}".strip()
    if head:
        fig.suptitle(head, fontsize=9)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.86 if rows == 1 else 0.92, wspace=0, hspace=0.05)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _pred_view(pred, gt):
    pv = _as_view(pred, "prediction")
    if pv["T"] != gt["T"]:
        raise ValueError(f"render: the prediction has {pv['T']} frames, the sequence {gt['T']}")
    if pv["object"] is None:
        pv["object"] = gt["object"]
    if pv["obj_pos"] is not None and _field(pred, "obj_rot") is None and gt["obj_rot"] is not None:
        pv["obj_rot"] = gt["obj_rot"]  # predictions carry the object's position only: orientation from its IMU
    return pv


def animate(views, path, writer, stride: int = 3, size=(3.2, 3.4), dpi: int = 72, even_pixels: bool = False,
            save_kwargs=None):
    """Animate render views (``[gt]`` or ``[gt, pred]``, from ``_as_view`` / ``_pred_view``) side by
    side, every ``stride``-th frame, and save with a matplotlib movie ``writer`` (PillowWriter for
    GIF, FFMpegWriter for MP4). Frame size (panels * size[0] * dpi, size[1] * dpi) pixels, rounded
    down to even numbers with ``even_pixels`` (H.264 needs them). -> path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    if int(stride) < 1:
        raise ValueError(f"render: stride must be >= 1, found {stride}")
    gt = views[0]
    frames = list(range(0, gt["T"], int(stride)))
    w, h = size[0] * len(views), size[1]
    if even_pixels:
        w, h = (int(w * dpi) // 2 * 2) / dpi, (int(h * dpi) // 2 * 2) / dpi
    fig = plt.figure(figsize=(w, h), dpi=dpi)
    axes = [fig.add_subplot(1, len(views), k + 1, projection="3d") for k in range(len(views))]
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92, wspace=0)
    names = ["ground truth", "prediction"]
    colors = ["#1f4e9c", "#6c3483"]
    box = _grid_box(views)
    scenes = [_Scene(ax, v, col, box) for ax, v, col in zip(axes, views, colors)]

    def update(i):
        t = frames[i]
        mid = gt["joints"][t, 0].copy()
        if gt["obj_pos"] is not None:
            mid = 0.5 * (mid + gt["obj_pos"][t])
        for sc, nm in zip(scenes, names):
            label = nm if len(views) > 1 else (gt["object"] or "")
            sc.update(t, mid, 1.3, f"{label}  frame {t}")
        return []

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim = FuncAnimation(fig, update, frames=len(frames), blit=False)
    try:
        anim.save(str(path), writer=writer, **(save_kwargs or {}))
    finally:
        plt.close(fig)
    return path


def render_gif(seq, path, pred=None, fps: float = 10.0, stride: int = 3, size=(3.2, 3.4), dpi: int = 72):
    """Write an animated GIF of ``seq`` (every ``stride``-th frame, played at ``fps``: ceil(T / stride)
    frames); with ``pred``, ground truth (left) and prediction (right) side by side. Frame size:
    (panels * size[0] * dpi, size[1] * dpi) pixels. -> path."""
    from matplotlib.animation import PillowWriter

    gt = _as_view(seq)
    views = [gt] + ([_pred_view(pred, gt)] if pred is not None else [])
    return animate(views, path, PillowWriter(fps=fps), stride, size, dpi)
