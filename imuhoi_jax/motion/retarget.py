"""Retarget a BVH clip onto the project's SMPL-24 tree (DESIGN section 1).

``retarget(clip, skeleton="auto", rest=None, fps=30, height=None) -> dict``:

1. **Joint map** (`skeletons.SKELETONS`): each SMPL joint takes one BVH joint (first candidate
   present); twist, share and extra bones are skipped: the mapped joints' world rotations already
   compose every rotation along the chain. Joints a rig lacks are inserted (`_insert_missing`).
2. **Rest reference**: the rig's zero pose is not the SMPL rest pose in general (Character Creator
   rigs point every limb up at zero). SMPL global rotations are world rotations relative to a rest
   pose: ``G_smpl(t) = G_bvh(t) G_bvh,rest^T W^T``, with W the yaw that turns the rest pose to face
   +Z with its left side at +X (SMPL's canonical rest), offsets from the rest joint positions.
   For ``cc`` the rest is the Character Creator T-pose shipped with the package
   (``assets/cc_base_tpose.json``), for the other rigs the zero pose when it is a T-pose, else
   one solved from the rig (``rest="auto"``, `rest_pose.rest_auto`; `skeletons.REST_DEFAULT`).
3. **Non-rigid links**: where a BVH joint between two mapped joints rotates on its own (the CC
   neck's NeckTwist02, a hip/pelvis split), the parent's rotation is corrected so that its SMPL
   children point where the BVH's do (a minimal swing for one child, with the link's median
   length over the clip as its offset; a Kabsch fit for several); what remains is the change of
   length of such a link (mm).
4. Units to metres (cm / m / inches from the rest height, `skeletons.unit_scale`), up axis to +Y,
   floor at y = 0 from the lowest foot joint, frame 0's pelvis above the origin, resampling to
   ``fps`` (`convert.common.Resampler`: decimation for integer ratios, else quaternion
   interpolation).
"""

from __future__ import annotations

import math

import numpy as np

from imuhoi_jax.model import body
from imuhoi_jax.io.bvh_clip import BVHClip, BVHError
from imuhoi_jax.io.bvh_kinematics import axis_to_y, bvh_forward_kinematics, fk_from_local, local_transforms
from imuhoi_jax.motion.rest_pose import rest_auto
from imuhoi_jax.io.skeletons import REST_DEFAULT, SKELETONS, detect_skeleton, load_joint_map, present_parents, resolve_map, rest_frame, strip_name, unit_scale
from imuhoi_jax.motion.synth_motion import aa_to_R, min_rot, rot_axis

__all__ = ["MAX_FK_ERR_M", "ZERO_LEN_M", "retarget"]


MAX_FK_ERR_M = 0.05  # a retarget whose FK misses the rig's own joints by more is refused, not written
ZERO_LEN_M = 1e-6  # m: a link or bone shorter than this has no direction (zero-length bones: OFFSET 0 0 0)


def _kabsch(A, B, w):
    """Rotation R minimising sum_k w_k |R a_k - b_k|^2. A, B: (F, K, 3); w: (K,) -> (F, 3, 3)."""
    H = np.einsum("k,fki,fkj->fij", w, B, A)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[:, 2, 2] = d
    return U @ D @ Vt


def _min_rot_or_eye(u, v) -> np.ndarray:
    """`min_rot` (F, 3) -> (F, 3, 3), the identity on frames where u or v has no length."""
    ok = (np.linalg.norm(u, axis=-1) > ZERO_LEN_M) & (np.linalg.norm(v, axis=-1) > ZERO_LEN_M)
    if np.all(ok):
        return min_rot(u, v)
    out = np.broadcast_to(np.eye(3), u.shape[:-1] + (3, 3)).copy()
    if np.any(ok):
        out[ok] = min_rot(u[ok], v[ok])
    return out


def _rigid_link(clip: BVHClip, child: int, parent: int) -> bool:
    """True when the BVH chain parent -> child has no rotating joint strictly between them."""
    k = clip.parents[child]
    while k != parent:
        if any(c.endswith("rotation") for c in clip.channels[k]) or \
                any(c.endswith("position") for c in clip.channels[k]):
            return False
        k = clip.parents[k]
    return True


def retarget(clip: BVHClip, skeleton="auto", rest=None, fps: float = 30.0, height: float | None = None,
             floor: bool = True, clearance: float = 0.02) -> dict:
    """Map a BVH clip onto SMPL-24 (module docstring). skeleton: "auto" | "cc" | "cmu" | "bandai" |
    "smpl" | a joint-map JSON path; rest: None (the skeleton's default) | "auto" | "zero" | "cc_tpose"
    | int frame | REST.bvh path.

    -> dict: ``pose`` (T, 24, 3, 3) local rotations, ``root`` (T, 3), ``joints`` (T, 24, 3),
    ``global_rot`` (T, 24, 3, 3), ``offsets`` (24, 3) (row 0 = rest pelvis position above the
    floor), float64; ``fps``; ``info`` (skeleton, rest, translation convention, units, up axis,
    mapped and ``interpolated`` joints, source fps, ``fk_err_max_m``: the largest distance between
    SMPL FK and the BVH's own joints the rig has, on the output frames).
    """
    from imuhoi_jax.io.convert.common import Resampler, forward_kinematics_np, orthonormalize

    if not fps > 0:
        raise BVHError(f"{clip.path}:1: output fps must be > 0, found {fps}")
    if clip.n_frames < 1:
        raise BVHError(f"{clip.path}:1: the clip has no frames")
    lines = None
    if skeleton == "auto":
        skeleton = detect_skeleton(clip)
    if skeleton in SKELETONS:
        cands, map_src = SKELETONS[skeleton], ""
        rest = REST_DEFAULT[skeleton] if rest is None else rest
    else:
        jm = load_joint_map(skeleton)
        cands, map_src, lines = jm["map"], jm["path"], jm["lines"]
        rest = (jm["rest"] if jm["rest"] is not None else "auto") if rest is None else rest
    idx = resolve_map(clip, cands, map_src, lines)
    present = [j for j in range(24) if idx[j] is not None]
    rpar = present_parents(idx)

    # resample the clip's channels' rotations and positions to fps first (BVH level), so the
    # SMPL result is compared with the BVH's own FK on the very same frames
    rot, trans = local_transforms(clip)
    rs = Resampler(clip.n_frames, clip.fps, fps)
    rot = rs.rotations(rot, "rotations")
    trans = rs.positions(trans, "translations")
    G, P = fk_from_local(clip, rot, trans)
    rest_info = {}
    if rest == "auto":
        Gr, Pr, rest_desc, rest_info = rest_auto(clip, idx)
    else:
        rest_fr, rest_desc = rest_frame(clip, rest)
        Gr, Pr = bvh_forward_kinematics(clip, rest_fr)
        Gr, Pr = Gr[0], Pr[0]

    # units and up axis, from the rest pose
    feet = [idx[j] for j in (7, 8, 10, 11) if idx[j] is not None]
    up_vec = Pr[idx[15]] - Pr[feet].mean(0)
    tall = float(np.linalg.norm(up_vec))
    if not tall > 0:
        raise BVHError(f"{clip.path}:1: the rest pose ({rest_desc}) puts the head {clip.names[idx[15]]!r} "
                       "at the feet: no up axis or height; pass --rest zero|FRAME|REST.bvh")
    C = axis_to_y(up_vec)
    if height is None:
        scale, unit = unit_scale(tall, clip.path, skeleton)
    else:
        if not 0.5 <= float(height) <= 2.5:
            raise BVHError(f"{clip.path}:1: --height {height} m is not a person's height (0.5-2.5)")
        scale, unit = float(height) / (tall * 1.075), "rescaled"  # head joint ~ 93 % of the height
    P = scale * np.einsum("ij,ftj->fti", C, P)
    G = np.einsum("ij,ftjk->ftik", C, G)
    Pr = scale * Pr @ C.T
    Gr = np.einsum("ij,tjk->tik", C, Gr)
    # canonical facing of the rest: left hip at +X, so the body faces +Z
    lr = Pr[idx[1]] - Pr[idx[2]]
    W = rot_axis(1, math.atan2(lr[2], lr[0]))  # W @ lr has z = 0, x > 0
    Pr_c = Pr @ W.T
    ip = [idx[j] for j in present]
    Gs = np.zeros((G.shape[0], 24, 3, 3))
    Gs[:, present] = G[:, ip] @ np.swapaxes(Gr[ip], -1, -2) @ W.T  # SMPL global rotations
    Pm = np.full((G.shape[0], 24, 3), np.nan)
    Pm[:, present] = P[:, ip]  # the mapped BVH joints
    offsets = np.zeros((24, 3))  # to the nearest mapped ancestor, for now
    for j in present[1:]:
        offsets[j] = Pr_c[idx[j]] - Pr_c[idx[rpar[j]]]

    # non-rigid links: correct the parent's rotation towards where its children are
    kids = {j: [c for c in present[1:] if rpar[c] == j] for j in present}
    for j in present:
        soft = [c for c in kids[j] if not _rigid_link(clip, idx[c], idx[j])]
        if not soft:
            continue
        cs = kids[j]
        A = np.einsum("fij,kj->fki", Gs[:, j], offsets[cs])  # where the rotation puts them
        B = Pm[:, cs] - Pm[:, j:j + 1]  # where they are
        if len(cs) == 1:
            # a link that bends inside: the rest direction, the clip's median length
            L = np.median(np.linalg.norm(B[:, 0], axis=-1))
            n0 = np.linalg.norm(offsets[cs[0]])
            if not (n0 > ZERO_LEN_M and L > ZERO_LEN_M):
                continue  # a link of no length has no direction to correct
            offsets[cs[0]] *= L / n0
            Cr = _min_rot_or_eye(A[:, 0], B[:, 0])
        else:
            w = np.linalg.norm(offsets[cs], axis=-1)
            if not w.sum() > ZERO_LEN_M:
                continue
            Cr = _kabsch(A, B, w / w.sum())
        Gs[:, j] = Cr @ Gs[:, j]
    try:
        Gs, offsets, interpolated = _insert_missing(Gs, offsets, idx, rpar)
    except ValueError as e:
        raise BVHError(f"{clip.path}:1: cannot insert the joint the rig lacks: {e}") from None
    pose = np.empty_like(Gs)
    pose[:, 0] = Gs[:, 0]
    for j in range(1, 24):
        pose[:, j] = np.swapaxes(Gs[:, body.SMPL_PARENTS[j]], -1, -2) @ Gs[:, j]
    pose = orthonormalize(pose)
    bad = [j for j in range(24) if not np.all(np.isfinite(pose[:, j]))]
    if bad:
        j = bad[0]
        src = clip.names[idx[j]] if idx[j] is not None else "interpolated"
        raise BVHError(f"{clip.path}:1: the retargeted rotation of {body.JOINT_NAMES[j]} ({src}) is not "
                       f"finite with the rest {rest_desc!r}: a bone of the rig has no length or direction "
                       "there; pass --rest zero|FRAME|REST.bvh or a joint map")

    rest_full = np.zeros((24, 3))
    for j in range(1, 24):
        rest_full[j] = rest_full[body.SMPL_PARENTS[j]] + offsets[j]
    offsets[0] = (0.0, -rest_full[[7, 8, 10, 11], 1].min() + clearance, 0.0)
    root = Pm[:, 0].copy()
    _, joints = forward_kinematics_np(offsets, pose, root)
    if floor:
        low = np.percentile(joints[:, [7, 8, 10, 11], 1].min(1), 1.0)
        shift_y = -(low - clearance)
    else:
        shift_y = 0.0
    shift = np.array([-root[0, 0], shift_y, -root[0, 2]])
    root = root + shift
    g_out, joints = forward_kinematics_np(offsets, pose, root)
    err_j = np.max(np.linalg.norm(joints[:, present] - (Pm[:, present] + shift), axis=-1), 0)
    if err_j.max() > MAX_FK_ERR_M:
        bad = body.JOINT_NAMES[present[int(np.argmax(err_j))]]
        raise BVHError(f"{clip.path}:1: the SMPL skeleton misses the rig's own {bad} by {err_j.max():.2f} m "
                       f"(more than {MAX_FK_ERR_M} m): the rest pose, joint map or position-channel reading "
                       f"({clip.translation}, {clip.translation_evidence}) does not fit this file")
    ax = int(np.argmax(np.abs(up_vec)))
    info = {"source": str(clip.path), "skeleton": skeleton if map_src == "" else map_src,
            "rest": rest_desc, "translation": clip.translation,
            "translation_evidence": clip.translation_evidence, "units": unit, "scale_to_m": scale,
            "up_axis": ("" if up_vec[ax] > 0 else "-") + "xyz"[ax],
            "source_fps": clip.fps, "fps": float(fps), "n_source_frames": clip.n_frames,
            "mapped": {body.JOINT_NAMES[j]: strip_name(clip.names[idx[j]]) for j in present},
            "interpolated": interpolated, "fk_err_max_m": float(err_j.max()),
            "fk_err_joint_m": {body.JOINT_NAMES[j]: float(e) for j, e in zip(present, err_j)}}
    if rest_info:
        info["rest_solve"] = rest_info
    if rest_info.get("fallback"):
        info["rest_fallback"] = rest_info["fallback"]
    return {"pose": pose, "root": root, "joints": joints, "global_rot": g_out, "offsets": offsets,
            "fps": float(fps), "info": info}


def _twist_angle(Q, d) -> np.ndarray:
    """Angle (rad) of the twist of rotations Q (..., 3, 3) about the unit axis d (swing-twist)."""
    from imuhoi_jax.io.convert.common import matrix_to_quat_np

    q = matrix_to_quat_np(Q)
    return np.angle(np.exp(2j * np.arctan2(q[..., 1:] @ d, q[..., 0])))


def _insert_missing(Gs, off_red, idx, rpar):
    """Insert the SMPL joints a rig lacks (docs/real-motion.md, "Sparse rigs").

    A missing joint M between SMPL parent A and the next mapped joint B of its chain sits on the
    rest segment A-B at SMPL's share of the segment length (``f``). Its global rotation is A's
    composed with the share ``f`` of the twist of B relative to A about the segment, when B is the
    only mapped joint hanging from M; any swing of M, or any rotation when other mapped joints
    hang from it (a missing spine3 carries the neck and both collars), would move a joint the rig
    has away from where the rig's own FK puts it. A missing leaf (hand, foot) continues its
    parent's bone (SMPL's offset, turned from SMPL's parent bone onto the rig's, scaled by its
    length) and takes its parent's rotation.

    Gs: (T, 24, 3, 3) SMPL global rotations of the mapped joints; off_red: (24, 3) offsets of the
    mapped joints from their nearest mapped ancestor (rpar). -> (Gs, offsets (24, 3) on the full
    tree, names of the interpolated joints)."""
    missing = [j for j in range(24) if idx[j] is None]
    if not missing:
        return Gs, off_red, []
    Gs = Gs.copy()
    R = {}  # rest positions
    for j in range(24):
        if idx[j] is not None:
            R[j] = np.zeros(3) if j == 0 else R[rpar[j]] + off_red[j]
    kids = {j: [c for c in range(24) if body.SMPL_PARENTS[c] == j] for j in range(24)}

    def hanging(j):  # mapped joints below j through missing joints only
        out = []
        for c in kids[j]:
            out += [c] if idx[c] is not None else hanging(c)
        return out

    d_def = body.default_offsets(1.75).astype(np.float64)
    d_len = np.linalg.norm(d_def, axis=-1)
    # process parents first; a mapped joint's rest position is known, a missing one's is set here
    for j in missing:
        p = body.SMPL_PARENTS[j]
        path, c = [j], min(kids[j], default=None)
        while c is not None and idx[c] is None:
            path.append(c)
            c = min(kids[c], default=None)
        if c is None:  # a leaf block: continue the parent's bone
            gp = body.SMPL_PARENTS[p]
            seg, seg_def = R[p] - R[gp], d_def[p]
            while np.linalg.norm(seg) <= ZERO_LEN_M and gp > 0:  # a zero-length bone: merge with the one above
                seg_def = seg_def + d_def[gp]
                gp = body.SMPL_PARENTS[gp]
                seg = R[p] - R[gp]
            if np.linalg.norm(seg) <= ZERO_LEN_M:
                raise ValueError(f"{body.JOINT_NAMES[j]}: every bone above it has zero length")
            turn = min_rot(seg_def, seg)
            R[j] = R[p] + (np.linalg.norm(seg) / np.linalg.norm(seg_def)) * (turn @ d_def[j])
            Gs[:, j] = Gs[:, p]
            continue
        f = d_len[j] / (d_len[j] + sum(d_len[k] for k in path[1:]) + d_len[c])
        R[j] = R[p] + f * (R[c] - R[p])
        if hanging(j) == [c] and np.linalg.norm(R[c] - R[j]) > ZERO_LEN_M:
            d = R[c] - R[j]
            d = d / np.linalg.norm(d)
            theta = _twist_angle(np.swapaxes(Gs[:, p], -1, -2) @ Gs[:, c], d)
            Gs[:, j] = Gs[:, p] @ aa_to_R((f * theta)[:, None] * d)
        else:
            Gs[:, j] = Gs[:, p]
    offsets = np.zeros((24, 3))
    for j in range(1, 24):
        offsets[j] = R[j] - R[body.SMPL_PARENTS[j]]
    return Gs, offsets, [body.JOINT_NAMES[j] for j in missing]
