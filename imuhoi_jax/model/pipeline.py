"""The IMU-HOI model as pure functions (DESIGN section 5; paper Sec. "Method").

    cfg = ModelConfig()                                    # frozen, hashable: a static jit arg
    params = init_params(jax.random.PRNGKey(0), cfg)       # {"stage1", "stage2", "stage3"}
    init = inputs.init_from_ground_truth(seq)              # or inputs.init_from_calibration(...)
    x = inputs.prepare_inputs(seq, cfg, init)              # Inputs, (T, ...) per field
    out = jax.jit(run, static_argnums=1)(params, cfg, x, init)   # Outputs, (T, ...) per field

    carry = init_carry(params, cfg, init)                  # streaming: same numbers as run
    carry, o = jax.jit(step, static_argnums=1)(params, cfg, carry, frame)   # frame: inputs.Frame
    f = make_step(params, cfg); carry, o = f(carry, frame)  # deployment: params baked in, 2-3x faster
    f = jit_run(cfg); out = f(params, xb, ib)               # batched run with the tuned XLA options,
                                                           # split over the CPU devices (JAX_NUM_CPU_DEVICES)

``run`` unrolls a whole sequence (each rnn with ``nn.rnn_scan``, the object fusion as one
``lax.scan`` carrying p̂_O(t-1)); ``jax.vmap(run, in_axes=(None, None, 0, 0))`` runs a batch of
equal-length sequences. ``step`` runs one frame with ``nn.rnn_step`` and keeps in its ``Carry``
everything that refers to the previous frame (LSTM states, previous object orientation for
ΔR_O, the stationarity window, previous FK joints for the finite-difference velocities, root,
fused object position, the last valid sensor samples).

Stages: ``stage1`` (contact prior, object and hand velocity), ``stage2`` (pose, root),
``stage3`` (object position); input preparation and S0 in ``inputs``; ``ModelConfig``,
``init_params`` and ``compiler_options`` in ``model_config`` (re-exported here).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from imuhoi_jax.model import nn, physics, stage1, stage2, stage3
from imuhoi_jax.model.inputs import Frame, InitState, Inputs, check_inputs, fallback_frame, hold_step, init_from_calibration, init_from_ground_truth, inputs_from_held, make_inputs, prepare_inputs, stack_trees
from imuhoi_jax.model.config import HEADS, XLA_CPU_OPTIONS, ModelConfig, compiler_options, init_params


# ----------------------------------------------------------------------------------- outputs
@struct.dataclass
class Outputs:
    """Per-frame outputs (leading T axis from ``run``; none from ``step``). World frame, m, m/s.

    Human (Stage II): pose (24, 3, 3) local rotations; global_rot (24, 3, 3); joints (24, 3)
    world; joints_rel (24, 3) FK joints with the pelvis at 0 (world orientation); root (3,);
    wrists (2, 3) world (L, R); reduced_pose_6d (10, 6) root-relative 6D of stage2.POSE_JOINTS;
    joint_vel (8, 3) SubPoser velocities of stage2.VEL_JOINTS, pelvis frame; trunk_joint_vel
    (6, 3) finite-difference velocities of stage2.TRUNK_JOINTS, pelvis frame;
    foot_contact_logits / foot_contact_prob (2,); foot_weight () TransPose fusion weight;
    root_vel_local (3,) trunk branch, pelvis frame; root_vel_trunk, root_vel_stance, root_vel (3,)
    world.
    Contact / velocity (Stage I): hand_vel (2, 3); obj_vel_raw, obj_vel (3,) (after the
    stationarity gate); stillness () per-frame score; stationarity () gate g (1 = moving);
    contact_logits_raw (2,); moving_logit (); contact_logits (2,) (temperature + gate);
    contact_prob (2,); contact_prior (3,) π.
    Object (Stage III): obj_pos (3,) p̂_O of ``cfg.head``; obj_pos_fk_left, obj_pos_fk_right,
    obj_pos_imu (3,) the three hypotheses; obj_pos_fk_only, obj_pos_imu_only (3,) the other
    heads; gate_logits (3,) z; gate_weights (3,) w; offset_dir (2, 3) u (object frame);
    offset_len (2,) l.
    Physics (``physics``, no learning; the same from ``run`` and ``step``): phys_residual (2,)
    rigid-fit residual per hand; phys_excitation (2,) forearm, phys_obj_excitation () object
    acceleration energy (log); phys_rel_gyro (2,) relative angular velocity; phys_hold (2,)
    hand-set hold score; phys_lever_arm (2, 3) latched lever arm (object frame, m);
    phys_foot_vel (2, 3) zero-velocity-integrated ankle velocities, phys_foot_still (2,) 1.0 at
    rest; phys_root_vel (3,) the inertial stride's root velocity (world, y = 0); phys_stride_ready
    () 1.0 once both feet rested; phys_walking () 1.0 in a gait (what the inertial fusion acts
    on); root_vel_learned (3,) the root velocity before the inertial fusion (= root_vel unless
    ``cfg.phys_root``).
    invalid_frame () bool: some sensor's sample was invalid and held.
    """

    pose: jax.Array
    global_rot: jax.Array
    joints: jax.Array
    joints_rel: jax.Array
    root: jax.Array
    wrists: jax.Array
    reduced_pose_6d: jax.Array
    joint_vel: jax.Array
    trunk_joint_vel: jax.Array
    foot_contact_logits: jax.Array
    foot_contact_prob: jax.Array
    foot_weight: jax.Array
    root_vel_local: jax.Array
    root_vel_trunk: jax.Array
    root_vel_stance: jax.Array
    root_vel: jax.Array
    hand_vel: jax.Array
    obj_vel_raw: jax.Array
    obj_vel: jax.Array
    stillness: jax.Array
    stationarity: jax.Array
    contact_logits_raw: jax.Array
    moving_logit: jax.Array
    contact_logits: jax.Array
    contact_prob: jax.Array
    contact_prior: jax.Array
    obj_pos: jax.Array
    obj_pos_fk_left: jax.Array
    obj_pos_fk_right: jax.Array
    obj_pos_imu: jax.Array
    obj_pos_fk_only: jax.Array
    obj_pos_imu_only: jax.Array
    gate_logits: jax.Array
    gate_weights: jax.Array
    offset_dir: jax.Array
    offset_len: jax.Array
    phys_residual: jax.Array
    phys_excitation: jax.Array
    phys_obj_excitation: jax.Array
    phys_rel_gyro: jax.Array
    phys_hold: jax.Array
    phys_lever_arm: jax.Array
    phys_foot_vel: jax.Array
    phys_foot_still: jax.Array
    phys_root_vel: jax.Array
    phys_stride_ready: jax.Array
    phys_walking: jax.Array
    root_vel_learned: jax.Array
    invalid_frame: jax.Array

    def to_numpy(self) -> dict:
        """-> {field: np.ndarray} (e.g. for ``np.savez``)."""
        import numpy as np

        return {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}


_S2_POSE_KEYS = ("pose", "global_rot", "joints_rel", "reduced_pose_6d", "joint_vel")


def _outputs(s1, s2, s3, root, invalid, phys):
    kw = {f"phys_{k}": phys[k] for k in physics.CUE_KEYS if k != "lever_info"}
    kw.update({k: s1[k] for k in ("hand_vel", "obj_vel_raw", "obj_vel", "stillness", "stationarity",
                                  "contact_logits_raw", "moving_logit", "contact_logits", "contact_prob",
                                  "contact_prior")})  # fmt: skip
    kw.update({k: v for k, v in s2.items() if k != "context"})
    kw.update(s3)
    joints = s2["joints_rel"] + root[..., None, :]
    return Outputs(root=root, joints=joints, wrists=joints[..., stage1.HAND_JOINTS, :], invalid_frame=invalid, **kw)


def _head(cfg, head):
    head = cfg.head if head is None else head
    if head not in HEADS:
        raise ValueError(f"head: expected one of {HEADS}, found {head!r}")
    return head


# ----------------------------------------------------------------------------------- offline
def _raw_body_acc(cfg, body_world):
    """The held raw body accelerations (..., 6, 3) m/s² from the world-frame features."""
    return body_world.reshape(*body_world.shape[:-1], 6, 9)[..., :3] * cfg.acc_scale


def physics_init(init: InitState) -> physics.PhysState:
    """The physics cues' state before frame 0 from S0 (its ankle velocities)."""
    return physics.init_state(init.joint_vel[np.array(physics.ANKLE_JOINTS)])


def run_physics(cfg: ModelConfig, x: Inputs, init: InitState) -> dict:
    """The ``physics`` cues over a sequence (one ``lax.scan``). -> {cue: (T, ...)}."""
    _, cues = physics.phys_sequence(cfg.fps, _raw_body_acc(cfg, x.body_world), x.imu_ori, x.obj_acc, x.obj_ori,
                                    physics_init(init))  # fmt: skip
    return cues


def run_stage1(params, cfg: ModelConfig, x: Inputs, init: InitState) -> dict:
    """Stage I over a sequence. -> dict (fields as in ``Outputs``, and "phys": the ``physics`` cues
    that Stages II and III read)."""
    phys = run_physics(cfg, x, init)
    s1, _, _ = stage1.apply(params["stage1"], cfg, x, stage1.initial_states(params["stage1"], init), step=False,
                            phys=phys)  # fmt: skip
    return {**s1, "phys": phys}


def run_stage2(params, cfg: ModelConfig, x: Inputs, init: InitState, phys=None):
    """Stage II over a sequence. phys: the ``physics`` cues (``run_stage1(...)["phys"]``; computed
    when None and ``cfg.phys_root`` needs them). -> (dict of the Stage II fields of ``Outputs``
    without root, root (T, 3))."""
    p2 = params["stage2"]
    st = stage2.initial_states(p2, init)
    pose_out, _ = stage2.pose_apply(p2, cfg, x, init.offsets, st, step=False)
    prev = nn.shift_prev(pose_out["joints_rel"])
    tr, _ = stage2.translation_apply(p2, cfg, x, pose_out, prev, st, step=False)
    tr["root_vel_learned"] = tr["root_vel"]
    if cfg.phys_root:
        phys = run_physics(cfg, x, init) if phys is None else phys
        tr["root_vel"] = stage2.inertial_sequence(p2["inertial_weight"], tr["root_vel"], phys["root_vel"],
                                                  phys["walking"])  # fmt: skip
    root = stage2.integrate_root(cfg, init.root, tr["root_vel"], pose_out["joints_rel"])
    return {**pose_out, **tr}, root


def run_stage3(params, cfg: ModelConfig, x: Inputs, init: InitState, s1: dict, joints_rel, root, head=None,
               fused_init=None) -> dict:
    """Stage III over a sequence from given Stage I outputs (``run_stage1``) and a body
    trajectory: joints_rel (T, 24, 3) FK joints with the pelvis at 0 (``Outputs.joints_rel``),
    root (T, 3) (predicted, or the ground truth for the "without root translation" protocol).
    fused_init (3,): the fused recurrence's p̂_O(-1) in place of ``init.obj_pos`` (training starts
    windows from a drifted estimate with it; the FK branches keep Eq. 4's offsets from ``init``).
    -> dict of the Stage III fields of ``Outputs``."""
    head = _head(cfg, head)
    p3 = params["stage3"]
    wrist_rel = joints_rel[..., stage1.HAND_JOINTS, :]
    wrist_world = wrist_rel + root[..., None, :]
    phys = s1["phys"] if "phys" in s1 else run_physics(cfg, x, init)
    out, _ = stage3.heads_apply(p3, cfg, x, s1, wrist_rel, wrist_world, stage3.initial_states(p3, init), False, head,
                                phys)  # fmt: skip
    dt = 1.0 / cfg.fps
    p0 = init.obj_pos if fused_init is None else fused_init
    p, p_imu = stage3.fuse_sequence(p0, out["gate_weights"], out["obj_pos_fk_left"], out["obj_pos_fk_right"],
                                    s1["obj_vel"], dt)  # fmt: skip
    out["obj_pos"], out["obj_pos_imu"] = p, p_imu
    out["obj_pos_imu_only"] = init.obj_pos + jnp.cumsum(s1["obj_vel"] * dt, 0)
    return out


def run(params, cfg: ModelConfig, inputs: Inputs, init: InitState, root_override=None, head=None) -> Outputs:
    """The whole model over one sequence (T frames). inputs: ``Inputs`` (``prepare_inputs`` /
    ``make_inputs``); init: ``InitState``. root_override (T, 3): replaces the predicted root
    (joints and the wrists that feed Stage III follow it; the "without root translation"
    protocol). head: overrides ``cfg.head`` ("fusion" | "fk_only" | "imu_only"); a Python string,
    so under jit pass it as static (``static_argnames="head"``) or use
    ``dataclasses.replace(cfg, head=...)``. -> ``Outputs`` with a leading T axis."""
    s1 = run_stage1(params, cfg, inputs, init)
    s2, root = run_stage2(params, cfg, inputs, init, s1["phys"])
    if root_override is not None:
        root = jnp.asarray(root_override, jnp.float32).reshape(root.shape)
    s3 = run_stage3(params, cfg, inputs, init, s1, s2["joints_rel"], root, head)
    return _outputs(s1, s2, s3, root, inputs.invalid_frame, s1["phys"])


# ----------------------------------------------------------------------------------- streaming
@struct.dataclass
class Carry:
    """Streaming state between frames (unbatched; vmap ``init_carry`` / ``step`` for a batch).

    states: {"stage1"|"stage2"|"stage3": {head: (h, c)}} LSTM states (L, H) each; offsets (24, 3)
    the body; last_valid: ``Frame`` held samples; prev_obj_ori (3, 3); still_hist (W-1,)
    previous stillness scores, newest first; prev_joints_rel (24, 3); root (3,) r(t-1);
    obj_pos (3,) p̂_O(t-1); obj_pos_imu_only (3,); phys: ``physics.PhysState``; inertial_buf
    (W, 3) the learned root velocities of the last W frames (``stage2.inertial_blend``); t ()
    int32 frames seen.
    """

    states: dict
    offsets: jax.Array
    last_valid: Frame
    prev_obj_ori: jax.Array
    still_hist: jax.Array
    prev_joints_rel: jax.Array
    root: jax.Array
    obj_pos: jax.Array
    obj_pos_imu_only: jax.Array
    phys: physics.PhysState
    inertial_buf: jax.Array
    t: jax.Array


def init_carry(params, cfg: ModelConfig, init: InitState) -> Carry:
    """The streaming state before frame 0, from S0 (``InitState``)."""
    fb = fallback_frame(init)
    return Carry(
        states={
            "stage1": stage1.initial_states(params["stage1"], init),
            "stage2": stage2.initial_states(params["stage2"], init),
            "stage3": stage3.initial_states(params["stage3"], init),
        },
        offsets=jnp.asarray(init.offsets, jnp.float32),
        last_valid=fb,
        prev_obj_ori=fb.obj_ori,
        still_hist=jnp.ones((cfg.stationarity_window - 1,), jnp.float32),
        prev_joints_rel=jnp.zeros((24, 3), jnp.float32),
        root=jnp.asarray(init.root, jnp.float32),
        obj_pos=jnp.asarray(init.obj_pos, jnp.float32),
        obj_pos_imu_only=jnp.asarray(init.obj_pos, jnp.float32),
        phys=physics_init(init),
        inertial_buf=jnp.zeros((stage2.INERTIAL_WINDOW, 3), jnp.float32),
        t=jnp.zeros((), jnp.int32),
    )


def step(params, cfg: ModelConfig, carry: Carry, frame: Frame):
    """One frame. frame: ``inputs.Frame`` with unbatched fields (imu_acc (6, 3), imu_ori (6, 3, 3),
    obj_acc (3,), obj_ori (3, 3)), raw: invalid samples (NaN/Inf, not a rotation) are held from
    the last valid one and flagged, never entering the carry. The object head is ``cfg.head``.
    -> (carry, Outputs without the T axis)."""
    head = _head(cfg, None)
    first = carry.t == 0
    held, valid = hold_step(frame, carry.last_valid)
    prev_ori = jnp.where(first, held.obj_ori, carry.prev_obj_ori)
    x = inputs_from_held(held, valid, prev_ori, cfg.acc_scale)
    st = carry.states
    phys_state, phys = physics.phys_update(cfg.fps, carry.phys, _raw_body_acc(cfg, x.body_world), x.imu_ori,
                                           x.obj_acc, x.obj_ori)  # fmt: skip
    s1, st1, hist = stage1.apply(params["stage1"], cfg, x, st["stage1"], step=True, still_hist=carry.still_hist,
                                 phys=phys)  # fmt: skip
    p2 = params["stage2"]
    pose_out, st2 = stage2.pose_apply(p2, cfg, x, carry.offsets, st["stage2"], step=True)
    jr = pose_out["joints_rel"]
    prev_jr = jnp.where(first, jr, carry.prev_joints_rel)
    tr, st2b = stage2.translation_apply(p2, cfg, x, pose_out, prev_jr, st["stage2"], step=True)
    tr["root_vel_learned"] = tr["root_vel"]
    inertial_buf = carry.inertial_buf
    if cfg.phys_root:
        tr["root_vel"], inertial_buf = stage2.inertial_blend(p2["inertial_weight"], tr["root_vel"], phys["root_vel"],
                                                             phys["walking"], inertial_buf)  # fmt: skip
    root = stage2.root_update(cfg, carry.root, tr["root_vel"], jr)
    wrist_rel = jr[stage1.HAND_JOINTS, :]
    s3, st3 = stage3.heads_apply(params["stage3"], cfg, x, s1, wrist_rel, wrist_rel + root, st["stage3"], True, head,
                                 phys)  # fmt: skip
    dt = 1.0 / cfg.fps
    p, p_imu = stage3.fuse_update(carry.obj_pos, s3["gate_weights"], s3["obj_pos_fk_left"], s3["obj_pos_fk_right"],
                                  s1["obj_vel"], dt)  # fmt: skip
    p_io = carry.obj_pos_imu_only + s1["obj_vel"] * dt
    s3.update(obj_pos=p, obj_pos_imu=p_imu, obj_pos_imu_only=p_io)
    new = Carry(
        states={"stage1": st1, "stage2": {**st2, **st2b}, "stage3": st3}, offsets=carry.offsets, last_valid=held,
        prev_obj_ori=held.obj_ori, still_hist=hist, prev_joints_rel=jr, root=root, obj_pos=p,
        obj_pos_imu_only=p_io, phys=phys_state, inertial_buf=inertial_buf, t=carry.t + 1,
    )  # fmt: skip
    return new, _outputs(s1, {**pose_out, **tr}, s3, root, x.invalid_frame, phys)


def make_step(params, cfg: ModelConfig):
    """A jitted streaming step with ``params`` baked in as compile-time constants:
    ``carry, out = f(carry, frame)``, the same numbers as ``step``.

    For deployment: XLA then folds the weight layout work (transposes, stacking the fused heads)
    into the executable, which cut the streaming latency 2-3x on 2 CPU cores (see docs/model.md).
    New parameter values need a new ``make_step`` (and a compilation).
    """
    return jax.jit(lambda carry, frame: step(params, cfg, carry, frame), compiler_options=compiler_options())


# a batch is split over the CPU devices only from this many sequences per device (B = 8 on 2
# devices was slower than one device, B = 64 1.45x faster; experiments/results/bench_model.md)
MIN_ROWS_PER_DEVICE = 8
# and runs with hoist_lstm_input=False from this many sequences per device (faster at 32, slower at 8)
IN_LOOP_MIN_ROWS = 32


def cpu_devices(devices=None) -> list:
    """The devices ``jit_run`` splits a batch over. devices: None = every local device when JAX
    runs on the CPU with several devices (``JAX_NUM_CPU_DEVICES=N`` in the environment or
    ``jax.config.update("jax_num_cpu_devices", N)`` before JAX starts; N = the number of cores
    was fastest), else one; an int N: the first N local devices; or a list of devices."""
    local = jax.local_devices()
    if devices is None:
        return local if jax.default_backend() == "cpu" else local[:1]
    if isinstance(devices, int):
        if not 1 <= devices <= len(local):
            raise ValueError(f"devices: asked for {devices}, JAX sees {len(local)} (on the CPU set "
                             "JAX_NUM_CPU_DEVICES=N before JAX starts)")
        return local[:devices]
    return list(devices)


class _BatchedRun:
    """``jit_run``'s callable: ``f(params, inputs, init) -> Outputs``. A batch of B sequences is
    split over the devices (data parallel: one XLA program per device, each on its own core)
    when B is a multiple of their number and has >= ``MIN_ROWS_PER_DEVICE`` rows per device;
    with >= ``IN_LOOP_MIN_ROWS`` rows per device it runs with ``hoist_lstm_input=False``."""

    def __init__(self, cfg, devices):
        from jax.sharding import Mesh

        from imuhoi_jax.train import distributed as D

        self.cfg, self.devices, self._jits = cfg, devices, {}
        self.batch_sharding = self.replicated = None
        if len(devices) > 1:
            mesh = Mesh(np.asarray(devices), (D.DATA_AXIS,))  # this process's devices (not make_mesh's global set)
            self.batch_sharding, self.replicated = D.batch_sharding(mesh), D.replicated(mesh)

    def split(self, batch_size: int) -> bool:
        """Whether a batch of ``batch_size`` sequences is split over the devices."""
        n = len(self.devices)
        return n > 1 and batch_size % n == 0 and batch_size >= n * MIN_ROWS_PER_DEVICE

    def config(self, batch_size: int) -> ModelConfig:
        """The config a batch of ``batch_size`` runs with (the same numbers as ``self.cfg``)."""
        rows = batch_size // len(self.devices) if self.split(batch_size) else batch_size
        if rows >= IN_LOOP_MIN_ROWS and self.split(batch_size):
            return dataclasses.replace(self.cfg, hoist_lstm_input=False)
        return self.cfg

    def for_batch(self, batch_size: int):
        """The jitted function a batch of ``batch_size`` runs (``.lower(...).compile()`` for AOT;
        its arguments then placed with ``place``)."""
        key = (self.split(batch_size), self.config(batch_size))
        if key not in self._jits:
            cfg = key[1]
            f = jax.vmap(lambda p, x, i: run(p, cfg, x, i), in_axes=(None, 0, 0))
            kw = {}
            if key[0]:
                kw = dict(in_shardings=(self.replicated, self.batch_sharding, self.batch_sharding),
                          out_shardings=self.batch_sharding)  # fmt: skip
            self._jits[key] = jax.jit(f, compiler_options=compiler_options(), **kw)
        return self._jits[key]

    def place(self, params, inputs, init):
        """(params, inputs, init) on the devices the batch runs on (replicated / split)."""
        if not self.split(jax.tree.leaves(inputs)[0].shape[0]):
            return params, inputs, init
        return (jax.device_put(params, self.replicated), *jax.device_put((inputs, init), self.batch_sharding))

    def __call__(self, params, inputs, init):
        return self.for_batch(jax.tree.leaves(inputs)[0].shape[0])(params, inputs, init)


def jit_run(cfg: ModelConfig, batched: bool = True, devices=None):
    """``jax.jit`` of ``run`` (``batched``: vmapped over a leading batch axis of inputs and init)
    with ``compiler_options()``: ``f(params, inputs, init) -> Outputs``, the same numbers as
    ``run`` to < 1e-6. Batched, a batch is split over ``cpu_devices(devices)`` (data parallel)
    when there are several: on a CPU, start the process with ``JAX_NUM_CPU_DEVICES`` = the number
    of cores (XLA runs each LSTM step's matmul on one core; one device per core runs B = 64
    ~1.45x faster on 2 cores, see docs/model.md). ``devices=1`` keeps one device."""
    f = lambda p, x, i: run(p, cfg, x, i)  # noqa: E731
    if not batched:
        return jax.jit(f, compiler_options=compiler_options())
    return _BatchedRun(cfg, cpu_devices(devices))
