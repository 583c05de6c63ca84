"""A scripted, stochastic demonstrator for the Franka kitchen that uses the true simulator state.

Control: the ``end_effector`` site follows task-space targets by damped least squares on
the MuJoCo site Jacobian (``mj_jacSite``), position and orientation; a joint that would
cross its limit is locked and the system re-solved. The env's actions are joint-velocity
commands that it turns into position-actuator targets (``target = observed qpos + 2 a dt``);
the demonstrator adds gravity compensation (``qfrc_bias / kp``) to the target, so a held
posture does not sag, and clips to the env's action box. The 9-d action actually sent is
what is recorded.

Between tasks the arm moves in joint space to the next skill's starting posture, found once by
driving the controller there from the initial state; each skill then grasps a handle or knob
or pushes a switch, and moves doors along their arcs about the hinge axis read from the model. Human-like
variation: a per-task speed factor, occasional short pauses, smooth (Ornstein-Uhlenbeck) noise on every
target, and two ways of doing the kettle (grasp nearer either end of the handle, approach from above or
from the front-side), the microwave (grasp low or high on the handle, approach straight or from
the side) and the slide cabinet (push the handle's edge or grasp it).

DART (Laskey et al. 2017), optional: with ``dart`` > 0 the action sent to the env is the
expert's action plus Gaussian noise of that deviation (clipped to the box), while the expert's
clean action for the state it reached is what is recorded. The recorded trajectories then drift
off the expert's own path and show how the expert comes back, which a noise-free scripted
expert's data never does.

CPU-independent: a dataset must be the same bytes on every machine, and this closed loop is chaotic
(one different rounding changes whole demonstrations), so its arithmetic avoids what varies with the
CPU: the least-squares solve, the small matrix products and norms are MuJoCo's ``mju_*`` routines
(no BLAS), and its sines, cosines and arc tangents are :mod:`harness.portable`'s (no libm).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np

from envs.kitchen.sim import EPISODE_STEPS, TASKS, KitchenSim
from harness.portable import atan2, cos, matmul, matvec, norm, sin

#: 2: a fixed set of 25 task orders; 3: no BLAS or libm in the expert (the same bytes on every CPU)
GENERATOR_VERSION = "kitchen-demo-3"

#: the gripper pointing forward (+y), fingers closing along world x (the initial posture's orientation)
R_FORWARD = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: the gripper pointing down, fingers closing along world y (a top grasp of the kettle handle)
R_DOWN = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
#: the kettle grasp points down and tilts forward by this much (rad): the wrist stays clear of the knobs
KETTLE_TILT = 0.6
#: the bottom-burner grasp points a little down (rad): level, joint 6 would reach its limit
BURNER_PITCH = -0.3
OPEN, CLOSED = 0.04, 0.0
#: the position actuators lag their targets: command this multiple of the solved joint step
LEAD = 1.3
#: the arm's initial posture, which the task's null space drifts toward with this gain
REST_POSTURE = np.array([0.148, -1.768, 1.844, -2.477, 0.26, 0.713, 1.595])
REST_GAIN = 0.05
#: action = (position target - observed qpos) / ACTION_SCALE (the env's 2 rad/s range times dt = 0.08 s)
ACTION_SCALE = 0.16

#: first-task shares of the paper's human data (microwave 58%, kettle 32%, bottom burner 10%)
FIRST_TASK = {"microwave": 0.58, "kettle": 0.32, "bottom burner": 0.10}
#: preference for each later task (normalised over what is left); the hinge door, once
#: open, blocks the upper cabinets, so it is only ever a sequence's last task
LATER_TASK = {"microwave": 1.0, "kettle": 1.2, "bottom burner": 0.9, "top burner": 0.8, "light switch": 1.0,
              "slide cabinet": 1.0, "hinge cabinet": 0.6}


#: where each skill starts: a point in front of what it handles (site name, offset) and the gripper
#: orientation; the arm reaches it by a joint-space move to a posture solved once from the initial state
APPROACH = {
    "microwave": ("microhandle_site", (0.0, -0.13, 0.0), "forward"),
    "kettle": ("kettle_site", (0.0, -0.08, 0.14), "kettle"),
    "bottom burner": ("knob2_site", (0.0, -0.13, 0.04), "pitched"),
    "top burner": ("knob4_site", (0.0, -0.14, 0.0), "forward"),
    "light switch": ("light_site", (0.05, -0.13, 0.0), "forward"),
    "slide cabinet": ("slide_site", (-0.02, -0.14, -0.02), "forward"),
    "hinge cabinet": ("hinge_site2", (0.0, -0.13, -0.02), "forward"),
}


def rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` (rad) about ``axis``, as a 3x3 matrix."""
    axis = np.array(axis, dtype=np.float64)
    mujoco.mju_normalize3(axis)
    q = np.concatenate([[cos(angle / 2)], sin(angle / 2) * axis])
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def quat2vel(q: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle in (-pi, pi]) of a unit quaternion (mju_quat2Vel at dt = 1)."""
    axis = np.array(q[1:], dtype=np.float64)
    angle = 2.0 * atan2(mujoco.mju_normalize3(axis), float(q[0]))
    if angle > np.pi:
        angle -= 2.0 * np.pi
    return axis * angle


def _preferred_order(rng: np.random.Generator, first: str, n_tasks: int = 4) -> tuple[str, ...]:
    """A task order starting with ``first``, later tasks by preference without repeats."""
    seq = [first]
    while len(seq) < n_tasks:
        left = [t for t in TASKS if t not in seq and (t != "hinge cabinet" or len(seq) == n_tasks - 1)]
        w = np.array([LATER_TASK[t] for t in left])
        seq.append(str(rng.choice(left, p=w / w.sum())))
    return tuple(seq)


#: the paper's human data: "25 different task sequences present in the dataset, of roughly equal
#: proportion", first tasks 58/32/10 % microwave/kettle/bottom burner: 14, 8 and 3 orders start with each
ORDERS_PER_FIRST = {"microwave": 14, "kettle": 8, "bottom burner": 3}


def _task_orders(seed: int = 0) -> tuple[tuple[str, ...], ...]:
    """The fixed set of 25 four-task orders (distinct, drawn once by the later-task preferences)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, ...]] = []
    for first, count in ORDERS_PER_FIRST.items():
        group: list[tuple[str, ...]] = []
        while len(group) < count:
            order = _preferred_order(rng, first)
            if order not in group:
                group.append(order)
        out += group
    return tuple(out)


TASK_ORDERS = _task_orders()
#: each order's probability: its first task's share over that task's orders (4.1, 4.0 and 3.3 %)
ORDER_WEIGHTS = np.array([FIRST_TASK[o[0]] / ORDERS_PER_FIRST[o[0]] for o in TASK_ORDERS])


def sample_sequence(rng: np.random.Generator) -> tuple[str, ...]:
    """A demonstration's task order: one of the 25 ``TASK_ORDERS`` by ``ORDER_WEIGHTS``."""
    return TASK_ORDERS[int(rng.choice(len(TASK_ORDERS), p=ORDER_WEIGHTS))]


class EpisodeOver(Exception):
    """The episode's step budget ran out."""


class TaskFailed(Exception):
    """A skill could not complete its task."""


@dataclass
class Recording:
    states: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)


class Demonstrator:
    """Drives one :class:`KitchenSim` through a task sequence; records (state, action) at every step."""

    def __init__(self, sim: KitchenSim, rng: np.random.Generator, max_steps: int = EPISODE_STEPS,
                 dart: float = 0.0) -> None:
        self.sim, self.rng, self.max_steps = sim, rng, max_steps
        #: deviation of the noise added to each executed action (DART; 0: the expert's actions as they are)
        self.dart = dart
        m = sim.model
        self.site_id = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i): i for i in range(m.nsite)}
        self.ee = self.site_id["end_effector"]
        self.kp = m.actuator_gainprm[:9, 0].copy()
        # the model's joint limits (the env's looser target clip, which is 0 for joint 6, is left to the env:
        # locking joint 6 there made the microwave arc fail far more often)
        self.lo = m.jnt_range[:7, 0] + 0.03
        self.hi = np.minimum(m.jnt_range[:7, 1], sim.env.robot_env.robot_pos_bound[:7, 1]) - 0.03
        self.jac_p, self.jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self.rec = Recording()
        self.noise = np.zeros(3)
        self.speed = 1.0
        self.state = None
        self.orientations = {"forward": R_FORWARD,
                             "pitched": matmul(rot_about([1, 0, 0], BURNER_PITCH), R_FORWARD),
                             "kettle": matmul(rot_about([1, 0, 0], KETTLE_TILT), R_DOWN)}
        self.postures: dict[str, np.ndarray] = {}

    def solve_postures(self) -> None:
        """Each skill's starting posture: where the controller takes the arm from the initial state.

        Run once per demonstrator on the simulator itself (reset before every demonstration), with
        the target noise off, so every skill starts from a posture it is known to work from.
        """
        rng, self.rng = self.rng, np.random.default_rng(0)
        dart, self.dart = self.dart, 0.0
        try:
            for task, (site, offset, orient) in APPROACH.items():
                self.state = self.sim.reset(0)
                self.noise[:] = 0.0
                self.go(self.site(site) + np.array(offset), self.orientations[orient], tol=0.005,
                        max_steps=80, noisy=False)
                self.postures[task] = self.sim.data.qpos[:7].copy()
        finally:
            self.rng, self.dart = rng, dart

    def transit(self, task: str, max_steps: int = 30) -> None:
        """A joint-space move to the task's starting posture (fingers open), at most ~0.14 rad a step."""
        goal = self.postures[task] + self.rng.normal(0.0, 0.02, 7)
        for _ in range(max_steps):
            q = self.sim.data.qpos[:7]
            dq = goal - q
            if np.abs(dq).max() < 0.05:
                return
            self.command(q + dq * min(1.0, 0.14 * self.speed / np.abs(dq).max()) * LEAD, OPEN)

    # ------------------------------------------------------------------ low level
    def site(self, name: str) -> np.ndarray:
        return self.sim.data.site_xpos[self.site_id[name]].copy()

    def joint(self, name: str) -> float:
        m = self.sim.model
        return float(self.sim.data.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]])

    def hinge(self, joint_name: str) -> tuple[np.ndarray, np.ndarray]:
        """A hinge joint's anchor and axis in world coordinates."""
        j = mujoco.mj_name2id(self.sim.model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
        return self.sim.data.xanchor[j].copy(), self.sim.data.xaxis[j].copy()

    @property
    def pos(self) -> np.ndarray:
        return self.sim.data.site_xpos[self.ee].copy()

    def done(self, task: str) -> bool:
        return task in self.sim.completed

    def _dls(self, d: mujoco.MjData, target: np.ndarray, R: np.ndarray, vmax: float,
             wmax: float) -> np.ndarray:
        """Joint step (7) that moves the end effector toward ``target``/``R`` by at most vmax / wmax."""
        m = self.sim.model
        q = d.qpos[:7]
        mujoco.mj_jacSite(m, d, self.jac_p, self.jac_r, self.ee)
        ep = target - d.site_xpos[self.ee]
        n = norm(ep)
        if n > vmax:
            ep = ep * vmax / n
        qc, qt, qe = np.zeros(4), np.zeros(4), np.zeros(4)
        mujoco.mju_mat2Quat(qc, d.site_xmat[self.ee])
        mujoco.mju_mat2Quat(qt, np.ascontiguousarray(R).ravel())
        mujoco.mju_negQuat(qc, qc)
        mujoco.mju_mulQuat(qe, qt, qc)
        er = quat2vel(qe)
        self.turn_left = nr = norm(er)
        if nr > wmax:
            er *= wmax / nr
        J = np.vstack([self.jac_p[:, :7], self.jac_r[:, :7]])
        e = np.concatenate([ep, er])
        free = np.ones(7, dtype=bool)
        dq = np.zeros(7)
        # the redundant joint's motion drifts toward a comfortable posture
        rest = REST_GAIN * (REST_POSTURE - q)
        for _ in range(4):
            dq[:] = 0.0
            dq[free] = self._damped_step(np.ascontiguousarray(J[:, free]), e, rest[free])
            crossing = ((q + dq < self.lo) & (dq < 0)) | ((q + dq > self.hi) & (dq > 0))
            if not (crossing & free).any():
                break
            free &= ~crossing
        return dq

    @staticmethod
    def _damped_step(J: np.ndarray, e: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """``pinv e + (I - pinv J) rest`` with ``pinv = J' (J J' + 1e-4 I)^-1``, by a Cholesky solve:
        ``rest + J' (J J' + 1e-4 I)^-1 (e - J rest)``."""
        m, n = J.shape
        A = np.zeros((m, m))
        mujoco.mju_mulMatMatT(A, J, J)
        A[np.diag_indices(m)] += 1e-4
        mujoco.mju_cholFactor(A, 0.0)
        Jr = np.zeros(m)
        mujoco.mju_mulMatVec(Jr, J, rest)
        y = np.zeros(m)
        mujoco.mju_cholSolve(y, A, e - Jr)
        out = np.zeros(n)
        mujoco.mju_mulMatTVec(out, J, y)
        return rest + out

    def command(self, arm_q: np.ndarray, grip: float) -> None:
        """One env step toward joint positions ``arm_q`` (7) and finger opening ``grip``; records it."""
        if self.sim.t >= self.max_steps:
            raise EpisodeOver
        d = self.sim.data
        target_q = np.concatenate([arm_q, [grip, grip]]) + d.qfrc_bias[:9] / self.kp
        action = np.clip((target_q - self.sim.observed_qpos) / ACTION_SCALE, -1.0, 1.0)
        self.rec.states.append(self.state)
        self.rec.actions.append(action)
        if self.dart > 0:  # execute a perturbed action; the clean one is the label
            action = np.clip(action + self.rng.normal(0.0, self.dart, action.shape), -1.0, 1.0)
        self.state = self.sim.step(action)

    def act(self, target: np.ndarray, R: np.ndarray, grip: float, vmax: float, wmax: float = 0.3) -> float:
        """One env step toward ``target`` (end-effector position) and orientation ``R``; the angle still to
        turn."""
        dq = self._dls(self.sim.data, target, R, vmax, wmax)
        turn = self.turn_left
        self.command(self.sim.data.qpos[:7] + dq * LEAD, grip)
        return turn

    def go(self, target: np.ndarray, R: np.ndarray = R_FORWARD, grip: float = OPEN, tol: float = 0.012,
           max_steps: int = 40, v: float = 0.06, until: Callable[[], bool] | None = None,
           noisy: bool = True) -> bool:
        """Move to ``target`` (with smooth noise) until within ``tol``, ``until()`` holds, or
        ``max_steps``."""
        for _ in range(max_steps):
            if noisy:
                self.noise += -0.3 * self.noise + self.rng.normal(0.0, 0.0015, 3)
            turn = self.act(target + self.noise, R, grip, v * self.speed)
            if until is not None and until():
                return True
            if until is None and norm(self.pos - target) < tol and turn < 0.1:
                return True
        return False

    def hold(self, n: int, R: np.ndarray = R_FORWARD, grip: float = OPEN) -> None:
        here = self.pos
        for _ in range(n):
            self.act(here, R, grip, 0.02)

    def grasp(self, R: np.ndarray = R_FORWARD) -> None:
        """Close the fingers where the hand is, until they stop (3 to 6 steps)."""
        here = self.pos
        for i in range(6):
            self.act(here, R, CLOSED, 0.02)
            if i >= 2 and np.abs(self.sim.data.qvel[7:9]).max() < 0.01:
                return

    def maybe_pause(self, R: np.ndarray, grip: float) -> None:
        if self.rng.random() < 0.12:
            self.hold(int(self.rng.integers(2, 6)), R, grip)

    def arc(self, joint_name: str, handle: np.ndarray, angle: float, R: np.ndarray, grip: float, task: str,
            n: int = 12, steps_per: int = 2, rotate_gripper: bool = False) -> None:
        """Move a grasped handle along its door's arc about the hinge, to ``angle`` from now."""
        anchor, axis = self.hinge(joint_name)
        r = handle - anchor
        for i in range(1, n + 1):
            Ri = rot_about(axis, angle * i / n)
            self.go(anchor + matvec(Ri, r), matmul(Ri, R) if rotate_gripper else R, grip, max_steps=steps_per,
                    v=0.05)
            if self.done(task) and i >= n * 0.6:
                return

    # ------------------------------------------------------------------ skills
    def retreat(self) -> None:
        """Back away from what the gripper touched (toward the robot and up a little)."""
        self.go(self.pos + np.array([0.0, -0.1, 0.03]), R_FORWARD, OPEN, tol=0.03, max_steps=8)

    def microwave(self) -> None:
        h = self.site("microhandle_site")
        high = self.rng.random() < 0.5
        grasp = h + np.array([0.0, -0.005, 0.04 if high else -0.01])
        if self.rng.random() < 0.5:  # straight in from the front
            self.go(grasp + np.array([0.0, -0.12, 0.0]), tol=0.03, max_steps=15)
        else:  # from the left, across the front of the door
            self.go(grasp + np.array([-0.1, -0.14, 0.06]), tol=0.04, max_steps=12)
            self.go(grasp + np.array([-0.02, -0.1, 0.02]), tol=0.03, max_steps=12)
        self.go(grasp, tol=0.01, max_steps=20)
        self.hold(2, grip=CLOSED)
        self.arc("microwave", self.pos, -1.0, R_FORWARD, CLOSED, "microwave", n=10, rotate_gripper=True)
        self.hold(2)
        self.retreat()

    def kettle(self) -> None:
        h = self.site("kettle_site")
        dx = self.rng.choice([-0.035, 0.025]) + self.rng.normal(0, 0.005)  # nearer which end of the handle
        # down and a little forward: the wrist stays clear of the knobs
        R = matmul(rot_about([1, 0, 0], KETTLE_TILT), R_DOWN)
        grasp = h + np.array([dx, 0.0, 0.0]) - 0.02 * R[:, 2]
        if self.rng.random() < 0.5:  # from above
            self.go(grasp + np.array([0.0, -0.03, 0.14]), R, tol=0.03, max_steps=15)
        else:  # from the front and a little to the side
            self.go(grasp + np.array([0.05 * np.sign(dx), -0.12, 0.08]), R, tol=0.04, max_steps=15)
        self.go(grasp - 0.07 * R[:, 2], R, tol=0.006, max_steps=20)
        self.go(grasp, R, tol=0.006, max_steps=15, v=0.025)
        self.grasp(R)
        self.go(self.pos + np.array([0.0, 0.0, 0.05]), R, CLOSED, tol=0.02, max_steps=10, v=0.03)
        self.maybe_pause(R, CLOSED)
        carry = grasp + np.array([0.03, 0.22, 0.04])
        self.go(carry, R, CLOSED, tol=0.02, max_steps=30, v=0.03)
        self.go(self.pos - np.array([0.0, 0.0, 0.04]), R, CLOSED, tol=0.01, max_steps=6, v=0.02)
        self.hold(2, R, OPEN)
        self.go(self.pos + np.array([0.0, -0.08, 0.06]), R, OPEN, tol=0.03, max_steps=8)

    def _knob(self, site: str, task: str, pitch: float = 0.0) -> None:
        k = self.site(site)
        R = matmul(rot_about([1, 0, 0], pitch), R_FORWARD)
        grasp = k - 0.02 * R[:, 2]
        self.go(grasp - 0.12 * R[:, 2], R, tol=0.03, max_steps=15)
        self.go(grasp - 0.06 * R[:, 2], R, tol=0.006, max_steps=15)
        self.go(grasp, R, tol=0.01, max_steps=8)
        self.grasp(R)
        turn = 1.0 + self.rng.normal(0, 0.05)
        for i in range(1, 9):
            self.go(grasp, matmul(rot_about([0, 1, 0], turn * i / 8), R), CLOSED, max_steps=2)
            if self.done(task) and i >= 6:
                break
        self.hold(2, matmul(rot_about([0, 1, 0], turn), R), OPEN)
        self.go(self.pos + np.array([0.0, -0.1, 0.0]), R, OPEN, tol=0.03, max_steps=8)

    def bottom_burner(self) -> None:
        self._knob("knob2_site", "bottom burner", pitch=BURNER_PITCH)

    def top_burner(self) -> None:
        self._knob("knob4_site", "top burner")

    def light_switch(self) -> None:
        s = self.site("light_site")
        start = s + np.array([0.05, -0.03, 0.0])
        self.go(start + np.array([0.0, -0.1, 0.0]), grip=CLOSED, tol=0.03, max_steps=15)
        self.go(start, grip=CLOSED, tol=0.01, max_steps=20)
        self.go(s + np.array([-0.1, -0.03, 0.0]), grip=CLOSED, max_steps=20, v=0.03,
                until=lambda: self.done("light switch"))
        self.hold(2, grip=CLOSED)
        self.go(self.pos + np.array([0.0, -0.1, 0.0]), grip=OPEN, tol=0.03, max_steps=8)

    def slide_cabinet(self) -> None:
        s = self.site("slide_site")
        if self.rng.random() < 0.5:  # push the handle's left edge, fingers closed
            start, grip = s + np.array([-0.04, -0.02, 0.0]), CLOSED
        else:  # grasp the handle and drag
            start, grip = s + np.array([0.0, -0.01, 0.0]), OPEN
        self.go(start + np.array([0.0, -0.12, -0.02]), grip=grip, tol=0.03, max_steps=15)
        self.go(start + np.array([0.0, -0.06, 0.0]), grip=grip, tol=0.006, max_steps=12)
        self.go(start, grip=grip, tol=0.01, max_steps=12)
        if grip == OPEN:
            self.grasp()
        self.go(start + np.array([0.3, 0.0, 0.0]), grip=CLOSED, max_steps=25, v=0.03,
                until=lambda: self.done("slide cabinet") and self.joint("slide_cabinet") > 0.2)
        self.hold(2, grip=OPEN)
        self.go(self.pos + np.array([0.0, -0.1, 0.0]), grip=OPEN, tol=0.03, max_steps=8)

    def hinge_cabinet(self) -> None:
        h = self.site("hinge_site2")
        grasp = h + np.array([0.0, -0.01, 0.0])
        self.go(grasp + np.array([0.0, -0.12, -0.02]), tol=0.03, max_steps=15)
        self.go(grasp + np.array([0.0, -0.06, 0.0]), tol=0.006, max_steps=12)
        self.go(grasp, tol=0.01, max_steps=12)
        self.grasp()
        self.arc("right_hinge_cabinet", self.pos, 1.55, R_FORWARD, CLOSED, "hinge cabinet", n=16)
        self.hold(2)
        self.retreat()

    SKILLS: ClassVar[dict[str, Callable[[Demonstrator], None]]] = {
        "microwave": microwave, "kettle": kettle, "bottom burner": bottom_burner, "top burner": top_burner,
        "light switch": light_switch, "slide cabinet": slide_cabinet, "hinge cabinet": hinge_cabinet}

    # ------------------------------------------------------------------ episodes
    def run(self, sequence: tuple[str, ...], seed: int) -> bool:
        """Do ``sequence`` from a reset with ``seed``; True when every task completed, in order, in time."""
        if not self.postures:
            self.solve_postures()
        self.state = self.sim.reset(seed)
        self.rec = Recording()
        self.noise[:] = 0.0
        try:
            for task in sequence:
                self.speed = float(self.rng.uniform(0.8, 1.2))
                self.transit(task)
                self.SKILLS[task](self)
                if not self.done(task):
                    raise TaskFailed(task)
                if len(self.sim.completed) < len(sequence):
                    self.maybe_pause(R_FORWARD, OPEN)
        except (EpisodeOver, TaskFailed):
            pass
        return tuple(self.sim.completed) == tuple(sequence)
