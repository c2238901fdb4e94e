"""Pydantic schemas of an experiment. Defaults are the paper's values (SPEC 2; Wang et al. 2026, sec. 4.1).

Units are in the field names (``_m``, ``_s``, ``_mps2``...) or the descriptions. Unknown keys
are errors everywhere (``extra="forbid"``). Cross-field checks that need the dynamics
(Schur stability, initial distances...) live in :mod:`tsnr_cli.config.checks`.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union, get_args

import numpy as np
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationInfo, field_validator

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


def _admits(annotation, types: tuple) -> bool:
    return annotation in types or any(_admits(a, types) for a in get_args(annotation))


def _holds_bool(value) -> bool:
    return isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value))


class Strict(BaseModel):
    # allow_inf_nan: .inf or .nan in a config reached the simulation and failed there (or ran on)
    model_config = ConfigDict(extra="forbid", validate_default=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_boolean_numbers(cls, value, info: ValidationInfo):
        # YAML reads yes/no/on/off/true/false as booleans, and pydantic took them as 1 and 0:
        # `horizon: yes` ran with N = 1, `u_max_mps2: yes` with 1 m/s^2
        # (a field of names that also takes yes/no, like controller.contraction: off, keeps it)
        annotation = cls.model_fields[info.field_name].annotation
        if _holds_bool(value) and _admits(annotation, (int, float)) and not _admits(annotation, (bool,)):
            raise ValueError("a yes/no value where a number is expected (YAML reads yes, no, on, off, true and "
                             "false as booleans)")
        return value


# --------------------------------------------------------------------------- matrices

MatrixSpec = Union[float, str, list[float], list[list[float]]]


def _matrix_checker(n_rows: int, n_cols: int | None = None, allow_minus_a: bool = False):
    n_cols = n_rows if n_cols is None else n_cols

    def check(value):
        if isinstance(value, str):
            if allow_minus_a and value.replace(" ", "") in ("-A", "A"):
                return value.replace(" ", "")
            raise ValueError("a string is allowed only as '-A' (the plant's A) for d_psi")
        if isinstance(value, (int, float)):
            if n_rows != n_cols:
                raise ValueError(f"a scalar needs a square matrix; give a {n_rows}x{n_cols} list of lists")
            return value
        if value and all(isinstance(v, (int, float)) for v in value):
            if len(value) != n_rows or n_rows != n_cols:
                raise ValueError(f"a diagonal needs {n_rows} numbers, got {len(value)}")
            return value
        if len(value) != n_rows or any(len(row) != n_cols for row in value):
            raise ValueError(f"needs shape {n_rows}x{n_cols}")
        return value

    return AfterValidator(check)


def as_matrix(spec, n_rows: int, n_cols: int | None = None, a: np.ndarray | None = None) -> np.ndarray:
    """Materialise a matrix field: scalar -> s I, list -> diag, list of lists -> itself, '-A' -> -A."""
    n_cols = n_rows if n_cols is None else n_cols
    if isinstance(spec, str):
        return (-1.0 if spec.startswith("-") else 1.0) * np.asarray(a, dtype=float)
    if isinstance(spec, (int, float)):
        return float(spec) * np.eye(n_rows)
    arr = np.asarray(spec, dtype=float)
    return np.diag(arr) if arr.ndim == 1 else arr


def Matrix(n: int, description: str, m: int | None = None, minus_a: bool = False):
    return Annotated[MatrixSpec, _matrix_checker(n, m, minus_a), Field(description=description)]


# --------------------------------------------------------------------------- sections


class SimulationConfig(Strict):
    dt_s: float = Field(0.1, gt=0, description="Control sampling period T [s]")
    duration_s: float = Field(100.0, gt=0, description="Simulated duration [s]; a multiple of dt_s")
    seed: int = Field(0, ge=0, le=2**63 - 1,  # stored as a 64-bit integer attribute
                      description="Seed of every random draw of the run (f1, message drops)")
    plant: Literal["discrete", "continuous", "net"] = Field(
        "discrete", description="discrete: SPEC 1 exactly; continuous: ZOH-integrated Hill ODE; net: spacecraft + lumped-mass net"
    )
    orbit_rate_radps: float = Field(7.2388e-5, ge=0, description="Mean motion w0 of the reference orbit [rad/s]")
    substeps: int = Field(20, ge=1, description="RK4 sub-steps per control step of the continuous plant")


PAPER_ADJACENCY = [
    [0, 0, 0, 0, 0],
    [0, 0, 1, 0, 0],
    [0, 1, 0, 1, 0],
    [0, 0, 1, 0, 1],
    [1, 0, 0, 1, 0],
]


class TopologyConfig(Strict):
    adjacency: list[list[int]] = Field(
        default_factory=lambda: [row[:] for row in PAPER_ADJACENCY],
        description="(M+1)x(M+1) adjacency, node 0 = virtual leader; a_ij = 1 when i receives from j",
    )

    @field_validator("adjacency")
    @classmethod
    def _binary(cls, value):
        for row in value:
            for v in row:
                if v not in (0, 1):
                    raise ValueError(f"entries must be 0 or 1, got {v}")
        return value


class FormationConfig(Strict):
    offsets_m: list[Vec3] = Field(
        default_factory=lambda: [[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6]],
        description="Offset d_i of each agent from the virtual leader [m]",
    )
    initial_positions_m: list[Vec3] = Field(
        default_factory=lambda: [[0, -6, 5], [0, -5, -5.5], [0, 6, -5], [0.5, 5, 5]],
        description="Initial position of each agent [m]",
    )
    initial_velocities_mps: list[Vec3] | None = Field(
        None, description="Initial velocity of each agent [m/s]; omitted = at rest",
        examples=[[[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]],
    )


class ReferenceTerm(Strict):
    kind: Literal["poly", "sin", "cos"] = Field(description="poly: sum coeffs[p] t^p; sin/cos: amplitude trig(omega t + phase)")
    coeffs: list[float] = Field(default_factory=list, description="Polynomial coefficients, constant first [m, m/s, m/s^2...]")
    amplitude_m: float = Field(0.0, description="Amplitude of a sin/cos term [m]")
    omega_radps: float = Field(0.0, description="Angular frequency of a sin/cos term [rad/s]")
    phase_rad: float = Field(0.0, description="Phase of a sin/cos term [rad]")


class ReferenceConfig(Strict):
    name: Literal["trajectory1", "trajectory2", "custom"] = Field(
        "trajectory1", description="trajectory1 (figs 3-13), trajectory2 (fig 14), or custom (axes below)"
    )
    x: list[ReferenceTerm] = Field(default_factory=list, description="Custom reference terms of the x axis")
    y: list[ReferenceTerm] = Field(default_factory=list, description="Custom reference terms of the y axis")
    z: list[ReferenceTerm] = Field(default_factory=list, description="Custom reference terms of the z axis")


class F1Params(Strict):
    amplitude_mps2: float = Field(0.005, ge=0, description="Half-width of the uniform draw per axis [m/s^2]")


class F2Params(Strict):
    scale: float = Field(1.0, ge=0, description="Multiplies the whole f2 profile of SPEC 4")


class F3Params(Strict):
    scale: float = Field(1.0, ge=0, description="Multiplies the clipped f3 profile of SPEC 4")
    clip_mps2: float = Field(0.01, gt=0, description="Each component is clipped to +-clip before scaling [m/s^2]")


class ConstantParams(Strict):
    value_mps2: Union[Vec3, list[Vec3]] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0], description="Constant acceleration, one 3-vector or one per agent [m/s^2]"
    )


DisturbanceKind = Literal["f1", "f2", "f3", "constant"]


class DisturbanceConfig(Strict):
    kind: Literal["none", "f1", "f2", "f3", "constant", "sum"] = Field(
        "f3", description="Environment disturbance; sum adds the kinds listed in components"
    )
    components: list[DisturbanceKind] = Field(default_factory=list, description="Kinds summed when kind = sum")
    fbar_mps2: Union[float, Literal["auto"]] = Field(
        "auto", description="Design bound on ||f||_2 used by the controller [m/s^2]; auto = the scenario's own bound"
    )
    f1: F1Params = Field(default_factory=F1Params)
    f2: F2Params = Field(default_factory=F2Params)
    f3: F3Params = Field(default_factory=F3Params)
    constant: ConstantParams = Field(default_factory=ConstantParams)

    @field_validator("fbar_mps2")
    @classmethod
    def _nonneg(cls, value):
        if value != "auto" and value < 0:
            raise ValueError("must be >= 0 or 'auto'")
        return value

    def active_kinds(self) -> list[str]:
        if self.kind == "none":
            return []
        if self.kind == "sum":
            return list(dict.fromkeys(self.components))
        return [self.kind]


class ObserverConfig(Strict):
    a_psi: Matrix(6, "A_psi: scalar gamma (gamma I6), diagonal or 6x6") = 0.5
    b_psi: Matrix(6, "B_psi: scalar, diagonal or 6x6") = 0.1
    c_psi: Matrix(6, "C_psi: scalar, diagonal or 6x6 (SPEC 12: -0.75 I6)") = -0.75
    d_psi: Matrix(6, "D_psi: '-A' (SPEC 12), scalar, diagonal or 6x6", minus_a=True) = "-A"


def _yaml_off(value):
    """YAML 1.1 reads a bare ``off`` as False; for the contraction it means 'off'."""
    return "off" if value is False else value


VARIANT_PRESETS = {
    # variant: (observer embedding, contraction, state used by uhat)
    "dlmpc": ("first", "worst_case", "observer"),
    "dlmpc-nominal": ("off", "nominal", "measured"),
    "dmpc": ("off", "off", "observer"),
    "auxiliary": ("first", "off", "observer"),
    "dlmpc-certified": ("horizon", "worst_case", "observer"),
}

#: the design fields of each variant when the config leaves them null (README, dlmpc-certified)
DESIGN_PRESETS = {
    "paper": {"terminal_cost": "none", "input_cost": "absolute", "lyapunov_weights": "given",
              "aux_compensation": "none", "input_weight": "given"},
    "dlmpc-certified": {"terminal_cost": "dare", "input_cost": "deviation", "lyapunov_weights": "theorem1",
                        "aux_compensation": "estimate", "input_weight": "bandwidth"},
}
DESIGN_FIELDS = ("terminal_cost", "input_cost", "lyapunov_weights", "aux_compensation", "input_weight")
#: the auxiliary law of dlmpc-certified: bandwidth [rad/s] and damping (README)
CERTIFIED_BANDWIDTH_RADPS = 0.1
CERTIFIED_DAMPING = 1.0
#: the paper's auxiliary gains (K_p, K_v), and aux_damping when only the bandwidth is given:
#: the paper's K at w = sqrt(9.4)
PAPER_GAIN = (9.4, 10.4)
PAPER_DAMPING = PAPER_GAIN[1] / (2.0 * math.sqrt(PAPER_GAIN[0]))


def preset_field(description: str, example: str):
    """A design field whose null means the variant's preset (:data:`DESIGN_PRESETS`)."""
    return Field(None, description=description + "; null = the variant's preset", examples=[example])


def _embedding_mode(value):
    """``true``/``false`` keep meaning the paper's ``first`` / ``off`` (YAML reads bare off as False)."""
    if value is True:
        return "first"
    if value is False:
        return "off"
    return value


class ControllerConfig(Strict):
    variant: Literal["dlmpc", "dlmpc-nominal", "dmpc", "auxiliary", "dlmpc-certified"] = Field(
        "dlmpc", description="Preset of embedding / contraction / aux_state and of the design fields (SPEC 8, README)"
    )
    embedding: Union[bool, Literal["first", "horizon", "off"], None] = Field(
        None, description="Observer embedding in the prediction: first (-zeta in the first predicted step, the paper's; "
        "true), horizon (-zeta held over every predicted step), off (false); null = the variant's preset", examples=["horizon"])
    contraction: Annotated[Literal["worst_case", "nominal", "off"] | None, BeforeValidator(_yaml_off)] = Field(
        None, description="Lyapunov contraction constraint; null = the variant's preset"
    )
    aux_state: Literal["observer", "measured"] | None = Field(
        None, description="State the auxiliary law uses: observer (x_o) or measured (x); null = the variant's preset"
    )
    horizon: int = Field(6, ge=1, le=200, description="Prediction horizon N [steps]")
    gain_position: float | None = Field(
        None, description="Auxiliary gain on position error, K = [kp I3, kv I3]; null = the paper's 9.4 (or the "
        "variant's preset law)", examples=[9.4])
    gain_velocity: float | None = Field(
        None, description="Auxiliary gain on velocity error; null = the paper's 10.4 (or the variant's preset law)",
        examples=[10.4])
    gain_matrix: list[list[float]] | None = Field(
        None, description="Full 3x6 gain K; overrides the two scalars",
        examples=[[[9.4, 0, 0, 10.4, 0, 0], [0, 9.4, 0, 0, 10.4, 0], [0, 0, 9.4, 0, 0, 10.4]]],
    )
    aux_bandwidth_radps: float | None = Field(
        None, gt=0, description="Auxiliary law as bandwidth w: K_p = w^2, K_v = 2 zeta w (exclusive with "
        "gain_position / gain_velocity / gain_matrix; sqrt(9.4) = 3.066 is the paper's) [rad/s]", examples=[3.066])
    aux_damping: float | None = Field(
        None, gt=0, description="Damping zeta of the auxiliary law given by aux_bandwidth_radps; null = the "
        "paper's 10.4 / (2 sqrt(9.4)) = 1.696", examples=[1.0])
    Q: Matrix(6, "Tracking weight Q") = 5.0
    R: Matrix(3, "Input weight R (used when input_weight = given)") = 1.0
    input_weight: Literal["given", "bandwidth"] | None = preset_field(
        "given: R as written; bandwidth: R = (lambda_max(Q) + lambda_max(P)) / w^4 I3 with w the "
        "auxiliary law's bandwidth, so that the MPC's unconstrained law is about as fast as it (README)", "bandwidth")
    P: Matrix(6, "Neighbour weight P (not given in the paper; default 5 I6)") = 5.0
    Q_e: Matrix(6, "Lyapunov weight on the tracking error (used when lyapunov_weights = given)") = 1.0
    Q_chi: Matrix(12, "Lyapunov weight on the observer error (used when lyapunov_weights = given)") = 1.0
    lyapunov_weights: Literal["given", "theorem1"] | None = preset_field(
        "given: Q_e and Q_chi as written; theorem1: from the discrete Lyapunov equations of A_e "
        "and A_chi, scaled for Theorem 1 (README)", "theorem1")
    terminal_cost: Literal["none", "dare"] | None = preset_field(
        "none (the paper); dare: ||x~(N) - tau(N)||^2 of (Pf - W), Pf the unconstrained LQR's infinite-horizon cost "
        "(discrete algebraic Riccati equation of A, B, W, R)", "dare")
    aux_compensation: Literal["none", "estimate"] | None = preset_field(
        "none: uhat = sat(K (tau - x_o) + u_n) (the paper); estimate: the auxiliary law also "
        "cancels the observer's disturbance estimate, + pinv(B) M zeta (README)", "estimate")
    input_cost: Literal["absolute", "deviation"] | None = preset_field(
        "absolute: ||u||_R (the paper); deviation: ||u - u_s||_R, u_s the reference input u_n "
        "(plus the input cancelling the disturbance estimate with embedding horizon)", "deviation")
    u_max_mps2: float = Field(0.02, gt=0, description="Input bound ||u||_inf [m/s^2]")
    solver: Literal["auto", "ipm", "clarabel", "ipopt"] = Field(
        "auto", description="Back-end of the per-agent problem: ipm (compiled conic interior point), clarabel, "
        "ipopt (CasADi reference); auto = the verified fastest (ipm)")
    on_infeasible: Literal["relax-contraction", "auxiliary"] = Field(
        "relax-contraction", description="What to do when the problem has no solution (SPEC 7)"
    )
    relax_penalty: float = Field(1e5, gt=0, description="Exact L1 penalty on the scaled contraction slack")

    @field_validator("gain_matrix")
    @classmethod
    def _gain_shape(cls, value):
        if value is not None and (len(value) != 3 or any(len(r) != 6 for r in value)):
            raise ValueError("needs shape 3x6")
        return value

    def resolved_flags(self) -> tuple[bool, str, str]:
        """(embedding on, contraction, aux_state) after applying the variant preset."""
        _, con, aux = VARIANT_PRESETS[self.variant]
        return (
            self.embedding_mode() != "off",
            con if self.contraction is None else self.contraction,
            aux if self.aux_state is None else self.aux_state,
        )

    def embedding_mode(self) -> str:
        """``first``, ``horizon`` or ``off`` after applying the variant preset."""
        return VARIANT_PRESETS[self.variant][0] if self.embedding is None else _embedding_mode(self.embedding)

    def design(self, name: str) -> str:
        """A field of :data:`DESIGN_FIELDS` after applying the variant preset."""
        value = getattr(self, name)
        if value is not None:
            return value
        return DESIGN_PRESETS.get(self.variant, DESIGN_PRESETS["paper"])[name]

    def explicit_gain_fields(self) -> list[str]:
        """The gain fields the config gives itself (not null)."""
        return [k for k in ("gain_position", "gain_velocity", "gain_matrix") if getattr(self, k) is not None]


class SafetyConfig(Strict):
    r_min_m: float = Field(10.0, gt=0, description="Minimum neighbour distance R_min [m]")
    r_max_m: float = Field(15.0, gt=0, description="Maximum neighbour distance R_max [m]")
    tightening: Union[Literal["none", "theorem1"], Annotated[float, Field(ge=0)]] = Field(
        "none", description="rho_ij: none, theorem1 (SPEC 11) or the margin rho_ij itself in metres"
    )


class CommunicationConfig(Strict):
    delay_steps: int = Field(0, ge=0, description="Communication delay D [control steps]")
    drop_probability: float = Field(0.0, ge=0, lt=1, description="Probability that one message on one link is lost")


class NetConfig(Strict):
    side_m: float = Field(8.0, gt=0, description="Side of the square net [m]")
    mesh_m: float = Field(1.0, gt=0, description="Mesh size l0 [m]; side/mesh must be a whole number")
    cable_length_m: float = Field(3.0, gt=0, description="Towing cable length [m]")
    cable_segments: int = Field(1, ge=1, description="Lumped elements per towing cable")
    density_kgpm3: float = Field(1440.0, gt=0, description="Cable density [kg/m^3]")
    youngs_modulus_pa: float = Field(124e9, gt=0, description="Young's modulus [Pa]")
    radius_m: float = Field(0.005, gt=0, description="Cable radius [m]")
    damping_ratio: float = Field(0.1, ge=0, description="Kelvin-Voigt damping ratio xi")
    spacecraft_mass_kg: float = Field(20.0, gt=0, description="Spacecraft mass m_sc (not in the paper) [kg]")
    substep_s: float | None = Field(None, gt=0, description="Integrator sub-step [s]; null = chosen automatically",
                                    examples=[2e-5])
    substep_safety: float = Field(0.9, gt=0, le=1, description="Fraction of the proven stability limit the automatic sub-step uses")
    record_every: int = Field(1, ge=1, description="Store net node states every n control steps")

    @field_validator("mesh_m")
    @classmethod
    def _mesh(cls, value, info):
        side = info.data.get("side_m")
        if side is not None and abs(side / value - round(side / value)) > 1e-9:
            raise ValueError(f"side_m / mesh_m = {side / value:g} must be a whole number")
        return value


class OutputConfig(Strict):
    path: str | None = Field(None, description="Result file; null = results/<config name>.h5",
                             examples=["results/f3.h5"])
    record_prediction: bool = Field(True, description="Store the broadcast predictions (K x M x N x 6)")


class ExperimentConfig(Strict):
    name: str | None = Field(None, description="Run name; null = the config file's stem", examples=["f3"])
    description: str = Field("", description="What this experiment reproduces (cite the paper's figure)")
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    topology: TopologyConfig = Field(default_factory=TopologyConfig)
    formation: FormationConfig = Field(default_factory=FormationConfig)
    reference: ReferenceConfig = Field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = Field(default_factory=DisturbanceConfig)
    observer: ObserverConfig = Field(default_factory=ObserverConfig)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    communication: CommunicationConfig = Field(default_factory=CommunicationConfig)
    net: NetConfig = Field(default_factory=NetConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)

    @property
    def n_agents(self) -> int:
        return len(self.formation.offsets_m)
