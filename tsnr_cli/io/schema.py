"""Every dataset of a result file, declared once (plain data: no h5py, cheap to import).

A dataset's ``kind`` says how its first axis grows with the run:

* ``sample``: one entry per sample, K+1 (x(0) .. x(K));
* ``step``: one entry per control step, K;
* ``node_sample``: one entry every ``record_every`` steps, K // record_every (net plant);
* ``static``: written once before the loop (no run axis).

``shape`` is the shape of one entry (the whole dataset for ``static``), in the symbols
M (spacecraft), N (horizon), P (neighbour pairs), NODES (net nodes), E (net elements),
C (cable-connected nodes per spacecraft) or numbers. ``when`` names the run feature a
dataset needs: ``prediction`` (output.record_prediction), ``net`` (the net plant),
``rk4`` (the continuous plant); None means every run.

Schema version 2 (this one) allocates every run-axis dataset at full length when the file
is created and counts finished steps in the scalar dataset ``steps_done``; version 1 grew
the datasets as the run went and counted in the root attribute ``steps_done``. Readers
take the first ``steps_done`` steps of either.
"""

from __future__ import annotations

from typing import NamedTuple

SCHEMA_VERSION = 2
FORMAT_NAME = "tsnr-result"

#: the scalar dataset that counts the finished control steps while a run is written
STEPS_DONE = "steps_done"


class DatasetSpec(NamedTuple):
    path: str
    kind: str  # sample | step | node_sample | static
    shape: tuple  # of one entry (static: of the dataset), symbols or ints
    dtype: str  # numpy dtype name; text is fixed-width UTF-8 ("S16"), so the file never grows
    unit: str
    meaning: str
    when: str | None = None


DATASETS: tuple[DatasetSpec, ...] = (
    # per sample (K+1)
    DatasetSpec("time", "sample", (), "float64", "s", "time of sample k"),
    DatasetSpec("state", "sample", ("M", 6), "float64", "m, m/s (x y z xd yd zd, Hill frame)", "spacecraft states x_i(k)"),
    DatasetSpec("reference", "sample", ("M", 6), "float64", "m, m/s", "reference states tau_i(k)"),
    DatasetSpec("distance", "sample", ("P",), "float64", "m", "neighbour distances, pairs in distance_pairs"),
    DatasetSpec("observer/x_o", "sample", ("M", 6), "float64", "m, m/s", "observer states x_o"),
    DatasetSpec("observer/x_e", "sample", ("M", 6), "float64", "m, m/s", "observer errors x_e"),
    DatasetSpec("observer/psi", "sample", ("M", 6), "float64", "1", "observer auxiliary states psi"),
    # per step (K)
    DatasetSpec("input", "step", ("M", 3), "float64", "m/s^2", "applied inputs u_i(k)"),
    DatasetSpec("input_aux", "step", ("M", 3), "float64", "m/s^2", "auxiliary inputs uhat_i(k)"),
    DatasetSpec("disturbance", "step", ("M", 3), "float64", "m/s^2 (mean over the step of what the plant applied)",
                "disturbance the plant applied"),
    DatasetSpec("lyapunov", "step", ("M",), "float64", "1 (V = 1/2 chi'Q_chi chi + 1/2 e'Q_e e)", "Lyapunov function V_i(k)"),
    DatasetSpec("observer/zeta", "step", ("M", 6), "float64", "m, m/s (-zeta estimates B f)", "disturbance estimate zeta"),
    DatasetSpec("prediction", "step", ("M", "N", 6), "float64", "m, m/s (x~(1..N|k))", "broadcast predictions",
                "prediction"),
    DatasetSpec("solver/path", "step", ("M",), "S16", "", "optimal, relaxed or auxiliary"),
    DatasetSpec("solver/status", "step", ("M",), "S256", "",
                "solver status of each attempt (UTF-8; longer ones cut, ending in ...)"),
    DatasetSpec("solver/fallback", "step", ("M",), "bool", "", "the step did not use the optimal solution"),
    DatasetSpec("solver/iterations", "step", ("M",), "int32", "", "solver iterations"),
    DatasetSpec("solver/solve_time_s", "step", ("M",), "float64", "s", "time inside the solver"),
    DatasetSpec("solver/wall_time_s", "step", ("M",), "float64", "s", "wall time of the controller call"),
    DatasetSpec("solver/objective", "step", ("M",), "float64", "1", "objective value (NaN for the auxiliary variant: no problem solved)"),
    DatasetSpec("solver/f_l", "step", ("M",), "float64", "1 (contraction value)", "contraction constraint value f_l (NaN without the contraction, and for the auxiliary variant)"),
    DatasetSpec("solver/violation", "step", ("M",), "float64", "mixed",
                "largest constraint violation of the applied plan: input box [m/s^2], distance [m] or scaled "
                "contraction excess, whichever is largest"),
    DatasetSpec("solver/active_min", "step", ("M", "M"), "bool", "", "minimum-distance constraints (i, j) active or violated (within 1e-6 m of R_min + rho_ij, or below)"),
    DatasetSpec("solver/active_max", "step", ("M", "M"), "bool", "", "maximum-distance constraints (i, j) active or violated (within 1e-6 m of R_max - rho_ij, or above)"),
    DatasetSpec("net/cable_tension", "step", ("M",), "float64", "N", "tension of each spacecraft's cable at the step end",
                "net"),
    DatasetSpec("net/force_on_spacecraft", "step", ("M", 3), "float64", "N",
                "force the cable transmits at each spacecraft (m_sc / (m_sc + cable half-mass) times tension "
                "minus that half-mass's inertia; it enters f as force / m_sc), step mean", "net"),
    DatasetSpec("net/energy_kinetic", "step", (), "float64", "J", "kinetic energy of the net nodes at the step end", "net"),
    DatasetSpec("net/energy_elastic", "step", (), "float64", "J", "elastic energy of every element at the step end",
                "net"),
    # every record_every steps (K // record_every)
    DatasetSpec("net/node_position", "node_sample", ("NODES", 3), "float64", "m", "net node positions", "net"),
    DatasetSpec("net/node_velocity", "node_sample", ("NODES", 3), "float64", "m/s", "net node velocities", "net"),
    DatasetSpec("net/node_time", "node_sample", (), "float64", "s", "time of the node record", "net"),
    # static
    DatasetSpec("distance_pairs", "static", ("P", 2), "int64", "", "1-based agent numbers of each neighbour pair"),
    DatasetSpec("adjacency", "static", ("M+1", "M+1"), "int64", "", "a_ij = 1 when i receives from j (row 0: leader)"),
    DatasetSpec("offsets", "static", ("M", 3), "float64", "m", "formation offsets d_i"),
    DatasetSpec("model/A", "static", (6, 6), "float64", "", "discrete Hill dynamics A"),
    DatasetSpec("model/B", "static", (6, 3), "float64", "", "discrete Hill input matrix B"),
    DatasetSpec("model/K", "static", (3, 6), "float64", "", "auxiliary gain K"),
    DatasetSpec("fbar", "static", (), "float64", "m/s^2", "disturbance bound the controller used"),
    DatasetSpec("plant/rk4_substeps", "static", (), "int64", "", "RK4 sub-steps per control step", "rk4"),
    DatasetSpec("net/substep_s", "static", (), "float64", "s", "integrator sub-step", "net"),
    DatasetSpec("net/substeps_per_step", "static", (), "int64", "", "sub-steps per control step", "net"),
    DatasetSpec("net/stability_limit_s", "static", (), "float64", "s", "integrator stability limit", "net"),
    DatasetSpec("net/omega_max_radps", "static", (), "float64", "rad/s", "highest element frequency", "net"),
    DatasetSpec("net/elements", "static", ("E", 2), "int64", "", "node indices of each net element", "net"),
    DatasetSpec("net/element_rest_length_m", "static", ("E",), "float64", "m", "element rest lengths", "net"),
    DatasetSpec("net/node_mass", "static", ("NODES",), "float64", "kg", "node masses", "net"),
    DatasetSpec("net/spacecraft_body_mass", "static", ("M",), "float64", "kg", "spacecraft masses", "net"),
    DatasetSpec("net/grid_shape", "static", (2,), "int64", "", "nodes along each side of the net", "net"),
    DatasetSpec("net/cable_nodes", "static", ("M", "C"), "int64", "", "net nodes each spacecraft's cable holds", "net"),
    DatasetSpec("net/cable_spacecraft", "static", ("M",), "int64", "", "spacecraft of each cable", "net"),
    DatasetSpec("net/cable_stiffness_npm", "static", ("M",), "float64", "N/m", "cable stiffness", "net"),
    DatasetSpec("net/node_position0", "static", ("NODES", 3), "float64", "m", "initial node positions", "net"),
    DatasetSpec("net/node_velocity0", "static", ("NODES", 3), "float64", "m/s", "initial node velocities", "net"),
    DatasetSpec(STEPS_DONE, "static", (), "int64", "", "control steps finished and on disk (-1: not even sample 0)"),
)

BY_PATH = {d.path: d for d in DATASETS}

#: root attributes a reader can rely on (the run's provenance is in others)
ATTRIBUTES = {
    "format": "always tsnr-result",
    "schema_version": "this layout's version",
    "complete": "True only once every step is on disk",
    "status": "running, complete, interrupted or failed: REASON",
    "steps_done": "finished steps when the file was closed (running files: the steps_done dataset)",
}


#: the axis a dataset's first dimension runs along, by kind (HDF5 dimension labels, xarray dims)
RUN_AXES = {"sample": "time", "step": "step", "node_sample": "node_time"}
#: what each shape symbol or size means as an axis
AXIS_NAMES = {"M": "agent", "N": "horizon", "P": "pair", "NODES": "node", "E": "element", "C": "cable_node",
              "M+1": "graph_node", 6: "component", 3: "axis", 2: "end"}
#: datasets whose axes the symbols alone do not name
AXIS_OVERRIDES = {"net/grid_shape": ("side",)}


#: axes whose dimension scale is a dataset of the run (their values are times); every other
#: axis gets a coordinate dataset of its own name at the root holding its index, counted
#: from AXIS_START (from 0 otherwise): netCDF readers (netCDF4, xarray with h5netcdf) need
#: a scale on every axis of a dataset or on none
AXIS_SCALES = {"time": "time", "node_time": "net/node_time"}
AXIS_START = {"agent": 1, "agent_2": 1, "horizon": 1}  # spacecraft 1..M, x~(1..N|k)
#: the names of the entries along an axis where the schema says what they are, with what they
#: are: the coordinates of those axes in Result.to_xarray() (the files' scales hold indices)
AXIS_LABELS = {
    "component": (("x", "y", "z", "xd", "yd", "zd"), "state component, Hill frame: position x y z, velocity xd yd zd"),
    "axis": (("x", "y", "z"), "Hill-frame axis"),
}


def axis_kind(name: str) -> str:
    """The axis a repeated one stands for: ``component`` of ``component_2``, ``agent`` of ``agent_2``."""
    base, _, number = name.rpartition("_")
    return base if base and number.isdigit() else name


def dimension_names(spec: DatasetSpec) -> tuple[str, ...]:
    """Names of a dataset's axes: its run axis, then one per entry of ``shape``; an axis
    that repeats gets a suffix (``solver/active_min``: step, agent, agent_2 = neighbour j)."""
    names = list(AXIS_OVERRIDES.get(spec.path, [AXIS_NAMES[s] for s in spec.shape]))
    if spec.kind != "static":
        names.insert(0, RUN_AXES[spec.kind])
    seen: dict[str, int] = {}
    out = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}_{seen[name]}")
    return tuple(out)


#: the root datasets that only hold an axis's coordinates (see AXIS_SCALES), not run data
COORDINATES = frozenset(n for d in DATASETS for n in dimension_names(d)) - set(AXIS_SCALES)


def markdown_table() -> str:
    """Every dataset as a Markdown table (the README's results table is this text)."""
    rows = ["| dataset | axes | unit | meaning |", "|---|---|---|---|"]
    for d in DATASETS:
        rows.append(f"| `{d.path}` | {', '.join(dimension_names(d)) or 'scalar'} | {d.unit} | {d.meaning}"
                    + (f" (only with {d.when})" if d.when else "") + " |")
    return "\n".join(rows)


def run_length(kind: str, n_steps: int, record_every: int = 1) -> int:
    """Length of a run-axis dataset of ``kind`` after ``n_steps`` finished steps."""
    if kind == "sample":
        return n_steps + 1
    if kind == "step":
        return n_steps
    if kind == "node_sample":
        return n_steps // record_every
    raise ValueError(f"{kind!r} has no run axis")


def run_layout(dims: dict, features: set) -> dict[str, tuple[tuple[int, ...], str]]:
    """``{path: (full shape, dtype)}`` of every run-axis dataset a run with ``dims`` (K, M,
    N, P, NODES, record_every) and ``features`` stores."""

    def size(sym):
        return sym if isinstance(sym, int) else dims[sym]

    out = {}
    for d in DATASETS:
        if d.kind == "static" or (d.when is not None and d.when not in features):
            continue
        n = run_length(d.kind, dims["K"], dims.get("record_every", 1))
        out[d.path] = ((n, *(size(s) for s in d.shape)), d.dtype)
    return out
