"""Dynamics of the 4-DOF slave, paper eq. 3: ``F_c tau = I(q) qdd + N(q, qd) + G(q) + delta``.

Generalized coordinates ``q = [d, phi, theta, g]`` (JOINT_NAMES order): insertion [m],
rotation about the insertion axis [rad], total bending angle of the module [rad], jaw
opening [rad]. Generalized forces are N for the translation and N*m for the others; ``tau``
is the vector of the four motor-shaft torques [N*m].

Model (a reduced Lagrangian model; every number lives in ``config/plant.yaml``)
--------------------------------------------------------------------------------
Frame: REP 103 base frame at the insertion port (x along the insertion axis, horizontal;
z up; gravity along -z), as in ``kinematics``. The module bends in the plane that contains
the insertion axis and is rotated by ``phi`` from the horizontal x-y plane.

* Masses. The carriage (``carriage_mass``) translates; the rotation hub
  (``rotation_hub_inertia``) turns with ``phi``. The module's mass is lumped at the middle
  of its backbone and the gripper's at its centre, on a constant-curvature arc of length
  ``module_length`` bent by ``theta`` (the dynamics ignore the small stage II
  redistribution of ``kinematics``). A lumped point at in-plane coordinates (x(theta),
  y(theta)) has velocity components ``(d' + x' theta', y' theta', y phi')`` (along the axis,
  in the bending plane, normal to it), so it adds ``m J^T J`` with
  ``J = [[1, 0, x', 0], [0, 0, y', 0], [0, y, 0, 0]]`` to the inertia: the rotation axis
  carries more inertia as the bent module's mass moves off the axis (``m y^2``), and
  translation and rotation stay decoupled. The gripper body adds its own rotational
  inertia (a slender rod) about the bending axis and, tilted, about the insertion axis.
* Drives. Motor j turns by ``psi = K q`` (motor rad per joint unit):
  translation through a lead screw (``2 pi / lead``), rotation through a gearhead, the
  deflection cable by ``u3 = r_c theta + e_rd phi`` (``r_c`` the cable's offset from the
  neutral axis; ``e_rd`` the cable-path twist as the hub turns, the cable running from
  the carriage through the hollow hub) on a drum through a gearhead, and the gripper cable
  by ``u4 = r_j g + e_g theta`` (bending pulls on the gripper cable path, offset ``e_g``
  from the neutral axis). The reflected rotor inertias ``K^T diag(J_m) K`` couple rotation
  with deflection and deflection with the gripper.
* ``F_c = K^T diag(eta)`` by virtual work, ``eta`` the transmission efficiency; the two
  cable efficiencies drop with bending by the capstan factor ``exp(-mu theta)``, the
  friction of a cable sliding through the bent module. K is lower triangular with a
  non-zero diagonal, so F_c is invertible for every q.
* ``N(q, qd)``: the Coriolis / centrifugal terms that follow from I(q), which depends on
  theta only: ``N_cor = I'(theta) qd theta' - e_theta (qd^T I'(theta) qd) / 2`` (Lagrange's
  equations; with it ``d/dt (qd^T I qd / 2) = qd^T (F_c tau - G - N_friction)``), plus
  joint-side viscous friction ``b qd`` and Coulomb friction smoothed as
  ``f_c tanh(qd / v_eps)``: a sign function would make the RK4 integrator chatter at
  zero velocity, and ``v_eps`` is chosen so that ``f_c / (v_eps I)`` stays below about
  5000 1/s, a slope a 0.2 ms RK4 substep integrates stably.
* ``G(q)`` (eq. 3 collects gravity and spring energies in it): gravity on the lumped
  masses, ``V = g sin(phi) sum(m y)``; the NiTi backbone's bending moment ``E I_area theta
  / L``, with ``I_area = pi (OD^4 - ID^4) / 64`` of the Table 1 tube
  (``backbone_bending_stiffness``); and a gripper return spring ``k_g g`` (assumption).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from sinus_common.joints import N_JOINTS, ConfigError, JointLimits
from sinus_common.yaml_errors import describe

FloatArray = npt.NDArray[np.float64]


def _vector_solver() -> Callable[[FloatArray, FloatArray], FloatArray]:
    """np.linalg.solve's own gufunc for one right-hand side, to be called directly: the
    same LAPACK solve, so the same numbers, without the wrapper's argument checks and
    error-state set-up, which take most of the time of a 4x4 solve (the plant solves 40
    a period). The matrices solved with it (inertia) are positive definite, so the
    wrapper's singular-matrix error is not needed. np.linalg.solve if numpy moved it."""
    try:
        from numpy.linalg import _umath_linalg

        solver: Callable[[FloatArray, FloatArray], FloatArray] = _umath_linalg.solve1
    except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
        solver = np.linalg.solve  # type: ignore[assignment]
    return solver


_solve_vector = _vector_solver()

# SlavePlant.step's delta when none is given (x - 0.0 is x: a zero delta is no delta).
_NO_DELTA = np.zeros(N_JOINTS)
_NO_DELTA.flags.writeable = False

# Below this argument the closed forms of the arc functions lose digits to cancellation;
# their Taylor series are used instead (truncation error < 1e-12 there).
_SERIES_BELOW = 0.05

_VECTOR_FIELDS = (
    "efficiency",
    "motor_rotor_inertia",
    "viscous_friction",
    "coulomb_friction",
    "coulomb_velocity_scale",
    "brake_damping",
    "torque_limit",
    "max_torque",
)
_POSITIVE_FIELDS = (
    "carriage_mass",
    "rotation_hub_inertia",
    "module_mass",
    "gripper_mass",
    "gripper_jaw_inertia",
    "module_length",
    "gripper_length",
    "backbone_youngs_modulus",
    "backbone_outer_diameter",
    "lead_screw_lead",
    "rotation_gear_ratio",
    "deflection_gear_ratio",
    "deflection_pulley_radius",
    "deflection_cable_offset",
    "gripper_gear_ratio",
    "gripper_pulley_radius",
    "gripper_jaw_pulley_radius",
    "motor_rotor_inertia",
    "coulomb_velocity_scale",
    "brake_damping",
    "torque_limit",
    "max_torque",
    "efficiency",
)
_NON_NEGATIVE_FIELDS = (
    "backbone_inner_diameter",
    "gripper_spring_stiffness",
    "gravity",
    "cable_friction_coefficient",
    "viscous_friction",
    "coulomb_friction",
)

# Parameters that perturbed() leaves alone: dimensions given by Table 1, transmission
# ratios fixed by machined parts, the constant of gravity, the numerical friction smoothing
# and the actuator / controller limits. Everything else is an uncertain physical quantity.
UNPERTURBED_FIELDS = frozenset(
    {
        "module_length",
        "gripper_length",
        "backbone_outer_diameter",
        "backbone_inner_diameter",
        "lead_screw_lead",
        "rotation_gear_ratio",
        "deflection_gear_ratio",
        "deflection_pulley_radius",
        "gripper_gear_ratio",
        "gripper_pulley_radius",
        "gravity",
        "coulomb_velocity_scale",
        "torque_limit",
        "max_torque",
        "limits",
    }
)


@dataclass(frozen=True, eq=False)
class PlantParams:
    """Physical parameters of the slave plant, SI units (kg, m, kg*m^2, N*m/rad, N*m*s/rad).

    4-vectors are in JOINT_NAMES order (translation, rotation, deflection, gripper);
    motor-side quantities (``motor_rotor_inertia``, ``torque_limit``, ``max_torque``) are at
    the motor shafts, friction and brake damping at the joints. ``config/plant.yaml``
    documents every field with its source. Arrays are read-only; derived constants are
    computed once here so the model functions stay cheap.
    """

    carriage_mass: float  # kg, moving mass of the translation carriage
    rotation_hub_inertia: float  # kg*m^2, rotating hub about the insertion axis
    module_mass: float  # kg, continuum module, lumped at mid-backbone
    gripper_mass: float  # kg, gripper, lumped at its centre
    gripper_jaw_inertia: float  # kg*m^2, jaws about their hinge
    module_length: float  # m, Table 1
    gripper_length: float  # m, Table 1
    backbone_youngs_modulus: float  # Pa, superelastic NiTi
    backbone_outer_diameter: float  # m, Table 1
    backbone_inner_diameter: float  # m, Table 1
    gripper_spring_stiffness: float  # N*m/rad, jaw return spring
    gravity: float  # m/s^2
    lead_screw_lead: float  # m per revolution
    rotation_gear_ratio: float  # motor rad per hub rad
    deflection_gear_ratio: float  # motor rad per drum rad
    deflection_pulley_radius: float  # m, deflection cable drum
    deflection_cable_offset: float  # m, moment arm r_c of the deflection cable
    rotation_cable_coupling: float  # m/rad, e_rd, deflection cable travel per hub rad
    gripper_gear_ratio: float  # motor rad per drum rad
    gripper_pulley_radius: float  # m, gripper cable drum
    gripper_jaw_pulley_radius: float  # m, r_j, gripper cable travel per jaw rad
    gripper_cable_offset: float  # m, e_g, gripper cable travel per bending rad
    cable_friction_coefficient: float  # 1, capstan mu along the bent module
    efficiency: FloatArray  # 1, transmission efficiency per drive
    motor_rotor_inertia: FloatArray  # kg*m^2, rotor (+ gearhead input) per motor
    viscous_friction: FloatArray  # N*s/m, N*m*s/rad at the joints
    coulomb_friction: FloatArray  # N, N*m at the joints
    coulomb_velocity_scale: FloatArray  # m/s, rad/s, tanh smoothing of Coulomb friction
    brake_damping: FloatArray  # N*s/m, N*m*s/rad at the joints while braking
    torque_limit: FloatArray  # N*m, what each motor can deliver (the plant clips here)
    max_torque: FloatArray  # N*m, controller saturation (<= torque_limit)
    limits: JointLimits = field(default_factory=JointLimits)

    # Derived constants (not fields of the YAML file).
    transmission: FloatArray = field(init=False, repr=False)
    drive_inertia: FloatArray = field(init=False, repr=False)
    constant_inertia: FloatArray = field(init=False, repr=False)
    backbone_area_moment: float = field(init=False, repr=False)
    backbone_bending_stiffness: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in _VECTOR_FIELDS:
            vector = np.array(getattr(self, name), dtype=np.float64)
            if vector.shape != (N_JOINTS,):
                raise ValueError(f"{name}: must be a list of {N_JOINTS} numbers")
            vector.flags.writeable = False
            object.__setattr__(self, name, vector)
        for f in dataclasses.fields(self):
            if f.init and f.name not in _VECTOR_FIELDS and f.name != "limits":
                value = getattr(self, f.name)
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ValueError(f"{f.name}: must be a number, got {value!r}")
                object.__setattr__(self, f.name, float(value))
        if not isinstance(self.limits, JointLimits):
            raise ValueError(f"limits: must be JointLimits, got {type(self.limits).__name__}")
        for f in dataclasses.fields(self):
            if f.init and f.name != "limits" and not np.all(np.isfinite(getattr(self, f.name))):
                raise ValueError(f"{f.name}: must be finite, got {_show(getattr(self, f.name))}")
        for name in _POSITIVE_FIELDS:
            if not np.all(np.asarray(getattr(self, name)) > 0.0):
                raise ValueError(f"{name}: must be positive, got {_show(getattr(self, name))}")
        for name in _NON_NEGATIVE_FIELDS:
            if not np.all(np.asarray(getattr(self, name)) >= 0.0):
                raise ValueError(
                    f"{name}: must be zero or positive, got {_show(getattr(self, name))}"
                )
        if np.any(self.efficiency > 1.0):
            raise ValueError(f"efficiency: must not exceed 1, got {self.efficiency.tolist()}")
        if np.any(self.max_torque > self.torque_limit):
            raise ValueError(
                f"max_torque: must not exceed torque_limit {self.torque_limit.tolist()}, "
                f"got {self.max_torque.tolist()}"
            )
        if self.backbone_inner_diameter >= self.backbone_outer_diameter:
            raise ValueError(
                "backbone_inner_diameter: must be below backbone_outer_diameter, "
                f"got {self.backbone_inner_diameter} >= {self.backbone_outer_diameter}"
            )
        self._derive()

    def _derive(self) -> None:
        # Motor angle per joint unit, psi = K q (module docstring, "Drives").
        deflection_drum = self.deflection_gear_ratio / self.deflection_pulley_radius
        gripper_drum = self.gripper_gear_ratio / self.gripper_pulley_radius
        k = np.zeros((N_JOINTS, N_JOINTS))
        k[0, 0] = 2.0 * math.pi / self.lead_screw_lead
        k[1, 1] = self.rotation_gear_ratio
        k[2, 1] = deflection_drum * self.rotation_cable_coupling
        k[2, 2] = deflection_drum * self.deflection_cable_offset
        k[3, 2] = gripper_drum * self.gripper_cable_offset
        k[3, 3] = gripper_drum * self.gripper_jaw_pulley_radius
        drive = k.T @ (self.motor_rotor_inertia[:, None] * k)
        drive = 0.5 * (drive + drive.T)  # exactly symmetric, not just to rounding
        constant = drive.copy()
        constant[0, 0] += self.carriage_mass
        constant[1, 1] += self.rotation_hub_inertia
        constant[3, 3] += self.gripper_jaw_inertia
        area_moment = (
            math.pi * (self.backbone_outer_diameter**4 - self.backbone_inner_diameter**4) / 64.0
        )
        for name, array in (("transmission", k), ("drive_inertia", drive)):
            array.flags.writeable = False
            object.__setattr__(self, name, array)
        constant.flags.writeable = False
        object.__setattr__(self, "constant_inertia", constant)
        object.__setattr__(self, "backbone_area_moment", area_moment)
        object.__setattr__(
            self,
            "backbone_bending_stiffness",
            self.backbone_youngs_modulus * area_moment / self.module_length,
        )


def _show(value: Any) -> str:
    return str(value.tolist()) if isinstance(value, np.ndarray) else repr(value)


def plant_field_names() -> tuple[str, ...]:
    """Names of the PlantParams fields a parameter file sets, ``limits`` excluded."""
    return tuple(f.name for f in dataclasses.fields(PlantParams) if f.init and f.name != "limits")


def plant_params_from_mapping(
    values: Mapping[str, Any], source: str | os.PathLike[str] = "<mapping>"
) -> PlantParams:
    """PlantParams from a mapping with the layout of ``config/plant.yaml``.

    Raises ConfigError naming ``source`` and the offending key.
    """
    if not isinstance(values, Mapping):
        raise ConfigError(source, "<top level>", "must be a mapping of parameter names")
    expected = (*plant_field_names(), "joint_limits")
    unknown = sorted(set(values) - set(expected))
    if unknown:
        raise ConfigError(source, str(unknown[0]), f"unknown key (known keys: {sorted(expected)})")
    missing = [name for name in expected if name not in values]
    if missing:
        raise ConfigError(source, missing[0], "missing key")
    limits_section = values["joint_limits"]
    if not isinstance(limits_section, Mapping) or set(limits_section) != {"lower", "upper"}:
        raise ConfigError(source, "joint_limits", "must be a mapping with keys lower, upper")
    try:
        limits = JointLimits(
            np.asarray(limits_section["lower"], dtype=float),
            np.asarray(limits_section["upper"], dtype=float),
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(source, "joint_limits", str(exc)) from exc
    kwargs = {name: values[name] for name in plant_field_names()}
    for name, value in kwargs.items():
        expect_list = name in _VECTOR_FIELDS
        if expect_list and not (isinstance(value, list) and len(value) == N_JOINTS):
            raise ConfigError(source, name, f"must be a list of {N_JOINTS} numbers, got {value!r}")
        items = value if expect_list else [value]
        for item in items:
            if isinstance(item, bool) or not isinstance(item, int | float):
                hint = (
                    " (YAML reads 5.0e10 as text: write 5.0e+10)" if isinstance(item, str) else ""
                )
                raise ConfigError(source, name, f"must be a number, got {item!r}{hint}")
    try:
        return PlantParams(**kwargs, limits=limits)
    except ValueError as exc:
        key, _, problem = str(exc).partition(": ")
        raise ConfigError(source, key, problem) from exc


def load_plant_params(path: str | os.PathLike[str]) -> PlantParams:
    """Read and validate a plant parameter file (layout of ``config/plant.yaml``).

    Raises ConfigError (naming the file and the key) for a missing, unknown, non-numeric,
    non-finite or non-physical value and for invalid YAML; OSError if the file cannot be
    read.
    """
    with open(path, encoding="utf-8") as stream:
        try:
            values = yaml.safe_load(stream)
        except yaml.YAMLError as exc:
            raise ConfigError(path, "<yaml>", f"not valid YAML: {describe(exc)}") from exc
    return plant_params_from_mapping(values if values is not None else {}, path)


def perturbed(params: PlantParams, rng: np.random.Generator, fraction: float = 0.15) -> PlantParams:
    """A plant that differs from ``params`` as a real one differs from its nominal model.

    Every physical parameter (all fields except UNPERTURBED_FIELDS), and every element of a
    vector parameter independently, is multiplied by ``1 + s * m`` with the sign ``s`` drawn
    from {-1, +1} and the magnitude ``m`` uniform in [fraction / 2, fraction]: each one
    deviates by 7.5-15 % for the default fraction, never less. Draws are made field by
    field in declaration order, so the same generator state gives the same plant.
    Efficiencies are capped at 1 after scaling. Joint limits, actuator limits, Table 1
    dimensions and transmission ratios are unchanged.
    """
    if not (math.isfinite(fraction) and 0.0 <= fraction < 1.0):
        raise ValueError(f"fraction must be in [0, 1), got {fraction}")
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(params):
        if not f.init or f.name in UNPERTURBED_FIELDS:
            continue
        value = getattr(params, f.name)
        size = N_JOINTS if f.name in _VECTOR_FIELDS else 1
        sign = rng.choice(np.array([-1.0, 1.0]), size=size)
        magnitude = rng.uniform(0.5 * fraction, fraction, size=size)
        factor = 1.0 + sign * magnitude
        if f.name in _VECTOR_FIELDS:
            scaled = np.asarray(value) * factor
            changes[f.name] = np.minimum(scaled, 1.0) if f.name == "efficiency" else scaled
        else:
            changes[f.name] = float(value * factor[0])
    return dataclasses.replace(params, **changes)


# --- arc geometry ---------------------------------------------------------------------
# A(u) = (1 - cos u) / u and B(u) = sin u / u with their first two derivatives: a point at
# arc length s on a constant-curvature arc of length L bent by theta sits at
# (s B(u), s A(u)) with u = theta s / L.


def _arc_functions(u: float) -> tuple[float, float, float, float, float, float]:
    if abs(u) < _SERIES_BELOW:
        u2 = u * u
        a = u * (0.5 - u2 * (1.0 / 24.0 - u2 / 720.0))
        da = 0.5 - u2 * (0.125 - u2 / 144.0)
        dda = u * (-0.25 + u2 * (1.0 / 36.0 - u2 / 960.0))
        b = 1.0 - u2 * (1.0 / 6.0 - u2 / 120.0)
        db = u * (-1.0 / 3.0 + u2 * (1.0 / 30.0 - u2 / 840.0))
        ddb = -1.0 / 3.0 + u2 * (0.1 - u2 / 168.0)
        return a, da, dda, b, db, ddb
    s, c = math.sin(u), math.cos(u)
    inv = 1.0 / u
    a = (1.0 - c) * inv
    da = (s - a) * inv
    dda = (c - 2.0 * da) * inv
    b = s * inv
    db = (c - b) * inv
    ddb = (-s - 2.0 * db) * inv
    return a, da, dda, b, db, ddb


def _lumped_geometry(theta: float, p: PlantParams) -> tuple[float, ...]:
    """In-plane coordinates of the lumped masses and their theta-derivatives.

    Returns (y_m, dx_m, dy_m, ddx_m, ddy_m, y_g, dx_g, dy_g, ddx_g, ddy_g): module mass at
    mid-backbone (s = L/2, u = theta/2), gripper mass at its centre, half a gripper length
    past the distal end along the tangent.
    """
    length = p.module_length
    a, da, dda, _, db, ddb = _arc_functions(0.5 * theta)
    half = 0.5 * length
    y_m = half * a
    dx_m, dy_m = 0.5 * half * db, 0.5 * half * da
    ddx_m, ddy_m = 0.25 * half * ddb, 0.25 * half * dda
    a, da, dda, _, db, ddb = _arc_functions(theta)
    h = 0.5 * p.gripper_length
    st, ct = math.sin(theta), math.cos(theta)
    y_g = length * a + h * st
    dx_g, dy_g = length * db - h * st, length * da + h * ct
    ddx_g, ddy_g = length * ddb - h * ct, length * dda - h * st
    return y_m, dx_m, dy_m, ddx_m, ddy_m, y_g, dx_g, dy_g, ddx_g, ddy_g


def _inertia_terms(
    theta: float, p: PlantParams, geometry: tuple[float, ...]
) -> tuple[FloatArray, float, float, float]:
    """I(theta) and the three non-zero entries (0,2), (1,1), (2,2) of dI/dtheta."""
    y_m, dx_m, dy_m, ddx_m, ddy_m, y_g, dx_g, dy_g, ddx_g, ddy_g = geometry
    mm, mg = p.module_mass, p.gripper_mass
    rod = mg * p.gripper_length**2 / 12.0  # gripper body as a slender rod
    st = math.sin(theta)
    inertia = p.constant_inertia.copy()
    inertia[0, 0] += mm + mg
    coupling = mm * dx_m + mg * dx_g
    inertia[0, 2] += coupling
    inertia[2, 0] += coupling
    inertia[1, 1] += mm * y_m * y_m + mg * y_g * y_g + rod * st * st
    inertia[2, 2] += mm * (dx_m * dx_m + dy_m * dy_m) + mg * (dx_g * dx_g + dy_g * dy_g) + rod
    d02 = mm * ddx_m + mg * ddx_g
    d11 = 2.0 * (mm * y_m * dy_m + mg * y_g * dy_g) + rod * math.sin(2.0 * theta)
    d22 = 2.0 * (mm * (dx_m * ddx_m + dy_m * ddy_m) + mg * (dx_g * ddx_g + dy_g * ddy_g))
    return inertia, d02, d11, d22


def _eq3_terms(
    qv: FloatArray, qdv: FloatArray, p: PlantParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(I, N, G) of eq. 3 sharing one evaluation of the arc geometry."""
    phi, theta = float(qv[1]), float(qv[2])
    geometry = _lumped_geometry(theta, p)
    inertia, d02, d11, d22 = _inertia_terms(theta, p, geometry)
    # Lagrange's equations for I = I(theta): N_cor = I' qd theta' - e_theta qd^T I' qd / 2.
    v0, v1, v2 = float(qdv[0]), float(qdv[1]), float(qdv[2])
    c0, c1, c2 = d02 * v2, d11 * v1, d02 * v0 + d22 * v2
    velocity = np.array([c0 * v2, c1 * v2, c2 * v2 - 0.5 * (v0 * c0 + v1 * c1 + v2 * c2), 0.0])
    velocity += p.viscous_friction * qdv
    velocity += p.coulomb_friction * np.tanh(qdv / p.coulomb_velocity_scale)
    y_m, _, dy_m, _, _, y_g, _, dy_g, _, _ = geometry
    mm, mg, weight = p.module_mass, p.gripper_mass, p.gravity
    gravity = np.array(
        [
            0.0,  # the insertion axis is horizontal
            weight * math.cos(phi) * (mm * y_m + mg * y_g),
            weight * math.sin(phi) * (mm * dy_m + mg * dy_g) + p.backbone_bending_stiffness * theta,
            p.gripper_spring_stiffness * float(qv[3]),
        ]
    )
    return inertia, velocity, gravity


# --- boundary checks -------------------------------------------------------------------


def _vector(value: npt.ArrayLike, name: str, size: int = N_JOINTS) -> FloatArray:
    vector = np.asarray(value, dtype=np.float64)
    if vector.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {vector.shape}")
    if not np.isfinite(vector).all():
        raise ValueError(f"{name} must be finite, got {vector.tolist()}")
    return vector


# --- eq. 3 terms -------------------------------------------------------------------------


def inertia_matrix(q: npt.ArrayLike, p: PlantParams) -> FloatArray:
    """I(q) of eq. 3, shape (4, 4), symmetric positive definite (kg, kg*m^2, kg*m)."""
    theta = float(_vector(q, "q")[2])
    return _inertia_terms(theta, p, _lumped_geometry(theta, p))[0]


def inertia_derivative(q: npt.ArrayLike, p: PlantParams) -> FloatArray:
    """dI/dtheta, shape (4, 4): I(q) depends on the bending angle only."""
    theta = float(_vector(q, "q")[2])
    _, d02, d11, d22 = _inertia_terms(theta, p, _lumped_geometry(theta, p))
    derivative = np.zeros((N_JOINTS, N_JOINTS))
    derivative[0, 2] = derivative[2, 0] = d02
    derivative[1, 1] = d11
    derivative[2, 2] = d22
    return derivative


def velocity_forces(q: npt.ArrayLike, qd: npt.ArrayLike, p: PlantParams) -> FloatArray:
    """N(q, qd) of eq. 3, shape (4,): Coriolis/centrifugal terms plus joint friction.

    Coulomb friction is ``f_c tanh(qd / v_eps)`` (module docstring).
    """
    return _eq3_terms(_vector(q, "q"), _vector(qd, "qd"), p)[1]


def gravity_elastic(q: npt.ArrayLike, p: PlantParams) -> FloatArray:
    """G(q) of eq. 3, shape (4,): gravity, NiTi backbone bending moment, gripper spring."""
    return _eq3_terms(_vector(q, "q"), np.zeros(N_JOINTS), p)[2]


def _force_coefficients(theta: float, p: PlantParams) -> FloatArray:
    capstan = math.exp(-p.cable_friction_coefficient * abs(theta))
    eta = p.efficiency * np.array([1.0, 1.0, capstan, capstan])
    result: FloatArray = p.transmission.T * eta
    return result


def force_coefficients(q: npt.ArrayLike, p: PlantParams) -> FloatArray:
    """F_c(q) of eq. 3, shape (4, 4): motor torques [N*m] to generalized forces.

    ``F_c = K^T diag(eta)``, upper triangular with a positive diagonal, so invertible.
    """
    return _force_coefficients(float(_vector(q, "q")[2]), p)


def potential_energy(q: npt.ArrayLike, p: PlantParams) -> float:
    """Potential energy whose gradient is G(q) [J]: gravity, backbone and gripper spring."""
    qv = _vector(q, "q")
    phi, theta = float(qv[1]), float(qv[2])
    y_m, *_ = _lumped_geometry(theta, p)
    y_g = _lumped_geometry(theta, p)[5]
    gravity = p.gravity * math.sin(phi) * (p.module_mass * y_m + p.gripper_mass * y_g)
    elastic = 0.5 * p.backbone_bending_stiffness * theta * theta
    return gravity + elastic + 0.5 * p.gripper_spring_stiffness * float(qv[3]) ** 2


def kinetic_energy(q: npt.ArrayLike, qd: npt.ArrayLike, p: PlantParams) -> float:
    """Kinetic energy ``qd^T I(q) qd / 2`` [J]."""
    qdv = _vector(qd, "qd")
    return 0.5 * float(qdv @ inertia_matrix(q, p) @ qdv)


def dynamics_terms(
    q: npt.ArrayLike, qd: npt.ArrayLike, p: PlantParams
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(I, N, G, F_c)`` of eq. 3 for one state, cheaper than four separate calls."""
    qv, qdv = _vector(q, "q"), _vector(qd, "qd")
    inertia, velocity, gravity = _eq3_terms(qv, qdv, p)
    return inertia, velocity, gravity, _force_coefficients(float(qv[2]), p)


class ModelTerms:
    """`dynamics_terms` compiled, for one parameter set: what a controller's nominal
    model evaluates once a control period.

    ``terms(q, qd)`` returns ``(I, N, G, F_c)`` as `dynamics_terms` does, evaluated by
    ``plant_kernel.model_terms``, the formulas of the plant's own compiled step: the
    same as the numpy functions but for numpy's tanh, which may differ in the last bit.
    A numpy evaluation costs ~15 array calls (~30 µs); compiled it is ~1 µs.
    `into(q, qd, inertia, velocity, gravity, coefficients)` writes them into the
    caller's arrays ((4, 4), (4,), (4,), (4, 4) float64, C-contiguous) unchecked, for a
    caller in a control loop that checked its state already.
    """

    def __init__(self, params: PlantParams) -> None:
        # Imported here, as SlavePlant does: numba is for the processes that run a model.
        from sinus_robot_sim.plant_kernel import model_terms, pack_plant

        self.params = params
        self._packed = pack_plant(params)
        self._kernel = model_terms
        # a partial, not a method: one Python frame less on a control period's path
        self.into: Callable[..., None] = functools.partial(model_terms, self._packed)

    def __call__(
        self, q: npt.ArrayLike, qd: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        qv, qdv = _vector(q, "q"), _vector(qd, "qd")
        inertia, coefficients = np.empty((N_JOINTS, N_JOINTS)), np.empty((N_JOINTS, N_JOINTS))
        velocity, gravity = np.empty(N_JOINTS), np.empty(N_JOINTS)
        self._kernel(self._packed, qv, qdv, inertia, velocity, gravity, coefficients)
        return inertia, velocity, gravity, coefficients


def _acceleration(
    qv: FloatArray, qdv: FloatArray, generalized_force: FloatArray, p: PlantParams
) -> FloatArray:
    inertia, velocity, gravity = _eq3_terms(qv, qdv, p)
    result: FloatArray = _solve_vector(inertia, generalized_force - velocity - gravity)
    return result


def joint_acceleration(
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    tau: npt.ArrayLike,
    p: PlantParams,
    delta: npt.ArrayLike | None = None,
) -> FloatArray:
    """qdd solving eq. 3, ``I qdd = F_c tau - N - G - delta``, shape (4,).

    ``tau``: motor torques [N*m], not saturated here; ``delta``: faults and uncertainties
    as generalized forces (eq. 3), zero if None.
    """
    qv, qdv, tauv = _vector(q, "q"), _vector(qd, "qd"), _vector(tau, "tau")
    force = _force_coefficients(float(qv[2]), p) @ tauv
    if delta is not None:
        force = force - _vector(delta, "delta")
    return _acceleration(qv, qdv, force, p)


def state_derivative(t: float, x: npt.ArrayLike, u: npt.ArrayLike, p: PlantParams) -> FloatArray:
    """``dx/dt`` for ``x = [q, qd]`` (8,) and motor torques ``u`` (4,), shape (8,).

    The python-control ``updfcn(t, x, u, params)`` signature; time-invariant (``t`` unused),
    no saturation and no joint stops (those belong to SlavePlant).
    """
    xv = _vector(x, "x", 2 * N_JOINTS)
    uv = _vector(u, "u")
    qv, qdv = xv[:N_JOINTS], xv[N_JOINTS:]
    qdd = _acceleration(qv, qdv, _force_coefficients(float(qv[2]), p) @ uv, p)
    return np.concatenate([qdv, qdd])


class SlavePlant:
    """The simulated slave: eq. 3 integrated with fixed-step RK4 between joint stops.

    The motor torque is held constant over each ``step`` (zero-order hold, as a 500 Hz
    drive does) and clipped to ``params.torque_limit``. Each step takes ``substeps`` RK4
    substeps; keep the substep at or below about 0.5 ms for the default parameters (the
    smoothed Coulomb friction is the stiffest term). After every substep a joint past a
    limit is put back on it and its velocity into the stop is zeroed (an inelastic stop).
    With ``brake=True`` the motor torque is ignored and ``params.brake_damping`` acts on
    every joint (a holding brake modelled as strong viscous damping, integrated by
    semi-implicit Euler with the damping implicit, so any damping is stable); elastic and
    gravity forces still act, so the braked module creeps at (backbone moment / damping),
    a few mrad/s.

    A step runs compiled (``plant_kernel.plant_step``, the same formulas as
    ``_eq3_terms`` and ``_force_coefficients``, which stay the numpy reference).
    """

    def __init__(
        self,
        params: PlantParams,
        q0: npt.ArrayLike,
        *,
        qd0: npt.ArrayLike | None = None,
        t0: float = 0.0,
        substeps: int = 10,
    ) -> None:
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0}")
        q = _vector(q0, "q0").copy()
        if not params.limits.contains(q, tolerance=1e-12):
            raise ValueError(
                f"q0 {q.tolist()} is outside the joint limits "
                f"[{params.limits.lower.tolist()}, {params.limits.upper.tolist()}]"
            )
        qd = np.zeros(N_JOINTS) if qd0 is None else _vector(qd0, "qd0").copy()
        # Imported here, not with the module: the compiled step (numba, its cache) is for
        # the processes that run a plant, not for every user of the model functions.
        from sinus_robot_sim.plant_kernel import STATE_SIZE, pack_plant, plant_step

        self._params = params
        self._packed = pack_plant(params)
        self._kernel = plant_step
        self._substeps = substeps
        # q, qd and the applied torque, which the kernel updates in place.
        self._state = np.zeros(STATE_SIZE)
        self._state[:N_JOINTS] = params.limits.clip(q)
        self._state[N_JOINTS : 2 * N_JOINTS] = qd
        self._t = float(t0)

    @property
    def params(self) -> PlantParams:
        """The (true) parameters the plant integrates."""
        return self._params

    @property
    def q(self) -> FloatArray:
        """Joint positions (4,) [m, rad, rad, rad], a copy."""
        return self._state[:N_JOINTS].copy()

    @property
    def qd(self) -> FloatArray:
        """Joint velocities (4,) [m/s, rad/s, ...], a copy."""
        return self._state[N_JOINTS : 2 * N_JOINTS].copy()

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._t

    @property
    def applied_torque(self) -> FloatArray:
        """Motor torques (4,) [N*m] applied in the last step, after clipping and braking."""
        return self._state[2 * N_JOINTS :].copy()

    def step(
        self,
        tau: npt.ArrayLike,
        dt: float,
        delta: npt.ArrayLike | None = None,
        *,
        brake: bool = False,
    ) -> None:
        """Advance by ``dt`` [s] under motor torques ``tau`` (4,) [N*m] held constant.

        ``delta`` (4,) adds faults/uncertainties as generalized forces (eq. 3), held
        constant over the step.
        """
        tau_v = np.asarray(tau, dtype=np.float64)
        delta_v = _NO_DELTA if delta is None else np.asarray(delta, dtype=np.float64)
        # The whole period, compiled: clipping or the brake, the substeps, the stops. The
        # kernel refuses a non-finite tau or delta (leaving the state alone); the checks'
        # errors are raised below, in the order and words of _vector.
        if not (
            tau_v.shape == delta_v.shape == (N_JOINTS,)
            and math.isfinite(dt)
            and dt > 0.0
            and self._kernel(
                self._packed, self._state, tau_v, delta_v, float(dt), self._substeps, bool(brake)
            )
        ):
            self._refuse(tau, dt, delta)
        self._t += dt

    @staticmethod
    def _refuse(tau: npt.ArrayLike, dt: float, delta: npt.ArrayLike | None) -> None:
        _vector(tau, "tau")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be positive and finite, got {dt}")
        if delta is not None:
            _vector(delta, "delta")
        raise AssertionError("a step refused without a reason")  # pragma: no cover
