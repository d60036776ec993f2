"""ParaView output: VTU files (through ``meshio``) and PVD time series.

Meshes (``meshio.Mesh``), all coordinates in the body frame A (m):

- the lattice (:func:`lattice_mesh`): one quad per panel, cell data ``circulation`` (m^2/s, the
  ring's bound circulation), ``pressure_jump`` (Pa, lower minus upper surface: the panel's
  normal force over its area, + along the panel normal, i.e. lift on a wing), ``surface``
  (index into the model's surfaces) and ``image`` (1 on the mirror image of a mirrored
  surface, 0 otherwise);
- the wake (:func:`wake_mesh`): one quad per wake panel, ``wake_circulation`` (m^2/s),
  ``surface``, ``image``;
- the beam (:func:`beam_mesh`): one line per element on the (deformed) nodes, point data
  ``displacement_a`` (m) and ``psi`` (rad, the nodal CRV), cell data ``internal_force_b`` (N:
  axial, shear y_b, shear z_b) and ``internal_moment_b`` (N m: torsion, bending about y_b and
  z_b) of each element in its material frame B (``stiffness @ strain`` at mid-element), and
  ``strain_b`` (6,).

:func:`write_series` writes any sequence of frames (dicts of named meshes: ``lattice``,
``wake``, ``beam``) as VTU files with a ``.pvd`` collection that ParaView opens as one animated
multiblock data set. :func:`state_meshes` gives the meshes of a coupled state (a march's
``final``), :func:`history_frames` those of every step of a march's outputs (deformed beam and
lattice; the circulation is not in the outputs). :func:`mode_frames` /
:func:`write_mode_series` animate a mode shape (a natural mode of the beam,
:func:`jaxsharp.beam.natural_modes`, or the structural part of a linear eigenvector,
:func:`eigenvector_shape`): the beam, and the lattice of a model with surfaces, displaced by
``Re(amplitude * shape * exp(i phase))`` over one period, with the point data ``mode_shape_re``
and ``mode_shape_im`` (n, 6) on the beam; for a free-flying model also moved as a rigid body by
the motion of its body frame in the eigenvector (:func:`eigenvector_rigid_motion`), every
coordinate then in the body frame of the steady (trimmed) flight.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

__all__ = ["lattice_mesh", "wake_mesh", "beam_mesh", "pressure_jump", "model_meshes",
           "state_meshes", "history_frames", "write_vtu", "write_meshes", "write_series",
           "mode_frames", "write_mode_series", "eigenvector_shape", "eigenvector_rigid_motion"]

_MIRROR = np.array([1.0, -1.0, 1.0])


def _meshio():
    try:
        import meshio
    except ImportError as err:  # pragma: no cover - a dependency of jaxsharp
        raise ImportError("ParaView output needs meshio (pip install meshio).") from err
    return meshio


def _quads(m: int, n: int, offset: int) -> np.ndarray:
    """Quad connectivity (m n, 4) of an (m+1, n+1) vertex grid numbered row-major."""
    i, j = np.meshgrid(np.arange(m), np.arange(n), indexing="ij")
    k = (i * (n + 1) + j).reshape(-1)
    return offset + np.stack([k, k + n + 1, k + n + 2, k + 1], axis=1)


def _grids_mesh(grids, mirrors, cell_fields: Mapping[str, Sequence]):
    """One quad mesh of several vertex grids (and their mirror images where flagged)."""
    meshio = _meshio()
    points, cells, data = [], [], {k: [] for k in cell_fields}
    data["surface"], data["image"] = [], []
    n_points = 0
    for s, (grid, mirror) in enumerate(zip(grids, mirrors, strict=True)):
        grid = np.asarray(grid, float)
        m, n = grid.shape[0] - 1, grid.shape[1] - 1
        for image in ((0, 1) if mirror else (0,)):
            g = grid * _MIRROR if image else grid
            points.append(g.reshape(-1, 3))
            cells.append(_quads(m, n, n_points))
            n_points += (m + 1) * (n + 1)
            for key, values in cell_fields.items():
                v = values[s]
                v = np.zeros((m, n)) if v is None else np.asarray(v, float)
                if v.shape != (m, n):
                    raise ValueError(f"{key} of surface {s} must have shape ({m}, {n}); got "
                                     f"{v.shape}.")
                data[key].append(v.reshape(-1))
            data["surface"].append(np.full(m * n, s, np.int32))
            data["image"].append(np.full(m * n, image, np.int32))
    if not points:
        return meshio.Mesh(np.zeros((0, 3)), [("quad", np.zeros((0, 4), int))])
    return meshio.Mesh(np.concatenate(points), [("quad", np.concatenate(cells))],
                       cell_data={k: [np.concatenate(v)] for k, v in data.items()})


def pressure_jump(lattice, panel_force_a) -> tuple[np.ndarray, ...]:
    """Pressure jump (Pa) per panel, per surface (M, N): the force on the ring segment on the
    panel's quarter chord (the last row adds the trailing-edge segment's) along the panel's unit
    normal, over the panel's area. ``panel_force_a`` as in :class:`~jaxsharp.uvlm.UVLMLoads`:
    per surface (M+1, N, 3) or (M, N, 3) forces (N)."""
    out = []
    for s, f in zip(lattice, panel_force_a, strict=True):
        v = np.asarray(s.vertices_a, float)
        f = np.asarray(f, float)
        m = v.shape[0] - 1
        fp = f[:m].copy()
        if f.shape[0] == m + 1:
            fp[-1] += f[m]
        c = np.cross(v[1:, 1:] - v[:-1, :-1], v[:-1, 1:] - v[1:, :-1])
        area = 0.5 * np.linalg.norm(c, axis=-1)
        normal = c / np.maximum(2.0 * area, 1e-300)[..., None]
        out.append(np.einsum("mni,mni->mn", fp, normal) / area)
    return tuple(out)


def lattice_mesh(lattice, circulation=None, pressure_jump=None, *, images: bool = True):
    """Quad mesh of a lattice (tuple of :class:`~jaxsharp.uvlm.Surface`), with optional
    ``circulation`` and ``pressure_jump`` per surface (M, N) (zeros where not given).
    ``images``: include the mirror images of mirrored surfaces."""
    k = len(lattice)
    return _grids_mesh([s.vertices_a for s in lattice],
                       [images and bool(s.mirror) for s in lattice],
                       {"circulation": circulation if circulation is not None else [None] * k,
                        "pressure_jump": (pressure_jump if pressure_jump is not None
                                          else [None] * k)})


def wake_mesh(wake_vertices_a, wake_circulation=None, *, mirrors=None):
    """Quad mesh of the wake grids (per surface (M_wake+1, N+1, 3)) with ``wake_circulation``
    (per surface (M_wake, N)); ``mirrors``: per surface, include the mirror image."""
    k = len(wake_vertices_a)
    return _grids_mesh(wake_vertices_a, mirrors if mirrors is not None else [False] * k,
                       {"wake_circulation": (wake_circulation if wake_circulation is not None
                                             else [None] * k)})


@eqx.filter_jit
def _element_loads(beam, q):
    from ..beam import element_strains

    strain = element_strains(beam, q)
    return strain, jnp.einsum("eij,ej->ei", beam.stiffness, strain)


def beam_mesh(beam, q=None):
    """Line mesh of a :class:`~jaxsharp.beam.BeamModel` on the nodes of ``q`` (n, 6) (default
    the reference state) with its displacements and internal loads per element."""
    from ..beam import reference_state

    meshio = _meshio()
    ref = np.asarray(reference_state(beam))
    q = ref if q is None else np.asarray(q, float)
    if q.shape != ref.shape:
        raise ValueError(f"beam_mesh: q must have shape {ref.shape}; got {q.shape}.")
    strain, loads = (np.asarray(a) for a in _element_loads(beam, jnp.asarray(q)))
    return meshio.Mesh(
        q[:, :3], [("line", np.asarray(beam.element_nodes, np.int64))],
        point_data={"displacement_a": q[:, :3] - ref[:, :3], "psi": q[:, 3:]},
        cell_data={"internal_force_b": [loads[:, :3]], "internal_moment_b": [loads[:, 3:]],
                   "strain_b": [strain]})


@eqx.filter_jit
def _lattice_vertices(model, q, controls):
    from ..coupled import lattice

    return tuple(s.vertices_a for s in lattice(model, q, controls=controls)[0])


def _deformed_lattice(model, q, controls):
    from ..uvlm import Surface

    controls = jnp.zeros(model.n_controls) if controls is None else jnp.asarray(controls)
    verts = _lattice_vertices(model, jnp.asarray(q), controls)
    return tuple(Surface(v, mirror=s.mirror, name=s.name) for v, s in zip(verts, model.surfaces,
                                                                         strict=True))


def model_meshes(model, q=None, controls=None, *, aero=None, loads=None, images=True
                 ) -> dict:
    """``{"lattice", "beam"[, "wake"]}`` meshes of an :class:`~jaxsharp.coupled.AeroelasticModel`
    deformed by ``q`` (n, 6) (default the reference state) with control deflections
    ``controls`` (rad). ``aero``: a :class:`~jaxsharp.uvlm.UVLMState` (circulation and wake);
    ``loads``: the :class:`~jaxsharp.uvlm.UVLMLoads` on this lattice (pressure jump)."""
    from ..beam import reference_state

    q = reference_state(model.beam) if q is None else q
    lat = _deformed_lattice(model, q, controls)
    circ = None if aero is None else [np.asarray(g) for g in aero.circulation]
    dp = None if loads is None else pressure_jump(lat, loads.panel_force_a)
    out = {"lattice": lattice_mesh(lat, circ, dp, images=images),
           "beam": beam_mesh(model.beam, q)}
    if aero is not None:
        out["wake"] = wake_mesh([np.asarray(w) for w in aero.wake_vertices_a],
                                [np.asarray(g) for g in aero.wake_circulation],
                                mirrors=[images and s.mirror for s in model.surfaces])
    return out


def state_meshes(model, state, *, loads=None, images=True) -> dict:
    """``{"lattice", "wake", "beam"}`` of a :class:`~jaxsharp.coupled.CoupledState` (e.g. a
    march's ``final``): its deformed structure, control deflections, circulation and wake."""
    return model_meshes(model, state.beam.q, state.controls, aero=state.aero, loads=loads,
                        images=images)


def history_frames(model, outputs, *, every: int = 1, images=True):
    """``(frames, times)`` of a march's :class:`~jaxsharp.coupled.CoupledOutputs`: every
    ``every``-th step's ``{"lattice", "beam"}`` (deformed lattice with its control deflections,
    beam with internal loads), for :func:`write_series`."""
    q = np.asarray(outputs.q)
    controls = np.asarray(outputs.controls)
    times = np.asarray(outputs.time)
    idx = range(0, len(times), int(every))
    frames = [model_meshes(model, q[k], controls[k], images=images) for k in idx]
    return frames, [float(times[k]) for k in idx]


def write_vtu(path, mesh) -> Path:
    """Write one mesh as a VTU file (binary, zlib-compressed)."""
    path = Path(os.fspath(path))
    _meshio().write(path, mesh, file_format="vtu")
    return path


def write_meshes(directory, meshes: Mapping, prefix: str = "") -> dict:
    """Write ``{name: mesh}`` as ``directory/<prefix><name>.vtu``; returns ``{name: path}``."""
    d = Path(os.fspath(directory))
    d.mkdir(parents=True, exist_ok=True)
    return {name: write_vtu(d / f"{prefix}{name}.vtu", mesh) for name, mesh in meshes.items()}


def write_series(directory, frames: Sequence[Mapping], times, name: str = "series") -> Path:
    """Write frames (each ``{part: mesh}``, the same parts in every frame) as
    ``directory/<name>_<part>_<k>.vtu`` and the collection ``directory/<name>.pvd`` (one
    data set per part and time; ParaView animates it). Returns the ``.pvd`` path."""
    d = Path(os.fspath(directory))
    d.mkdir(parents=True, exist_ok=True)
    times = [float(t) for t in times]
    if len(times) != len(frames):
        raise ValueError(f"write_series: {len(frames)} frames but {len(times)} times.")
    parts = list(frames[0]) if frames else []
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    width = max(4, len(str(max(len(frames) - 1, 0))))
    for k, (frame, t) in enumerate(zip(frames, times, strict=True)):
        if list(frame) != parts:
            raise ValueError(f"write_series: frame {k} has parts {list(frame)}, frame 0 "
                             f"{parts}.")
        for p, part in enumerate(parts):
            file = f"{name}_{part}_{k:0{width}d}.vtu"
            write_vtu(d / file, frame[part])
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part=str(p),
                          name=part, file=file)
    ET.indent(root)
    path = d / f"{name}.pvd"
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="utf-8")
    return path


def eigenvector_shape(system, model, vector) -> np.ndarray:
    """The structural part of an eigenvector of a coupled linear model, as a complex mode shape
    (n, 6) on all nodes (clamped nodes, and the reference node of a free-flying model, zero):
    the ``q`` entries of ``vector`` (``Eigen.vectors[:, k]``, the states of ``system``, a
    :class:`~jaxsharp.linear.DescriptorStateSpace` from
    :func:`~jaxsharp.linear.linearize_coupled`) on the free nodes of ``model``."""
    from ..linear import free_nodes as _free_nodes

    vector = np.asarray(vector)
    if vector.shape != (system.states.size,):
        raise ValueError(f"eigenvector_shape: vector must have shape ({system.states.size},) "
                         f"(the states of the system); got {vector.shape}.")
    parts = [system.states.unravel(jnp.asarray(np.real(v)))
             for v in (vector, vector.imag if np.iscomplexobj(vector) else 0 * vector.real)]
    if not isinstance(parts[0], Mapping) or "q" not in parts[0]:
        raise ValueError("eigenvector_shape: the system's states have no 'q' entry (a coupled "
                         "linear model from jaxsharp.linear.linearize_coupled is needed).")
    free = _free_nodes(model)
    shape = np.zeros((model.beam.n_nodes, 6), complex)
    shape[free] = np.asarray(parts[0]["q"]) + 1j * np.asarray(parts[1]["q"])
    return shape


def eigenvector_rigid_motion(system, vector, s) -> tuple[np.ndarray, np.ndarray]:
    """The rigid-body part of an eigenvector of a free-flying coupled linear model:
    ``(rotation, translation)``, each (3,) complex, the small rotation (rad) and the
    displacement (m) of the body frame A away from its steady motion, both in the body axes of
    the operating point (the trimmed frame A0, which flies on at ``v_a`` without rotating).

    ``rotation = E(euler) @ d_euler`` (the body-axis rotation vector of the Euler-angle entries,
    :func:`~jaxsharp.rigid.euler_rate_matrix`); ``translation = (d_v_a + rotation x v_a) /
    s``, the perturbed flight-path rate ``C_ga v_a`` integrated for the eigenvalue ``s`` (1/s;
    zero translation where ``|s| < 1e-9``), with ``euler`` and ``v_a`` those of
    ``system.x_op``. ``vector``: ``Eigen.vectors[:, k]``, the states of ``system`` (a
    :class:`~jaxsharp.linear.DescriptorStateSpace` of a free-flying model, with ``'euler'`` and
    ``'v_a'`` states). A point ``x_a`` of the body moves to ``x_a + translation + rotation x
    x_a`` (first order); :func:`mode_frames` applies it as a finite rotation."""
    from ..rigid import euler_rate_matrix

    vector = np.asarray(vector)
    if vector.shape != (system.states.size,):
        raise ValueError(f"eigenvector_rigid_motion: vector must have shape "
                         f"({system.states.size},) (the states of the system); got "
                         f"{vector.shape}.")
    s = complex(s)
    if not np.isfinite(s):
        raise ValueError(f"eigenvector_rigid_motion: s must be finite (1/s); got {s}.")
    op = system.states.unravel(system.x_op)
    if not isinstance(op, Mapping) or "euler" not in op or "v_a" not in op:
        raise ValueError("eigenvector_rigid_motion: the system's states have no 'euler' and "
                         "'v_a' entries (a free-flying coupled linear model is needed).")
    parts = [system.states.unravel(jnp.asarray(np.real(v)))
             for v in (vector, vector.imag if np.iscomplexobj(vector) else 0 * vector.real)]
    d_euler = np.asarray(parts[0]["euler"]) + 1j * np.asarray(parts[1]["euler"])
    d_v_a = np.asarray(parts[0]["v_a"]) + 1j * np.asarray(parts[1]["v_a"])
    rotation = np.asarray(euler_rate_matrix(jnp.asarray(op["euler"]))) @ d_euler
    v_a = np.asarray(op["v_a"], float)
    rate = d_v_a + np.cross(rotation, v_a)
    translation = rate / s if abs(s) >= 1e-9 else np.zeros(3, complex)
    return rotation, translation


def mode_frames(model, shape, *, q=None, amplitude=None, n_frames: int = 24, images=True,
                controls=None, rigid_motion=None):
    """``(frames, phases)`` of a mode shape over one period, for :func:`write_series`.

    ``model``: an :class:`~jaxsharp.coupled.AeroelasticModel` (frames ``{"lattice", "beam"}``,
    the lattice following the beam) or a :class:`~jaxsharp.beam.BeamModel` (``{"beam"}``).
    ``shape`` (n, 6), real or complex, nodal ``[R_a, psi]`` (``Modes.shapes[k]``, or
    :func:`eigenvector_shape`). Frame ``k`` is the state ``q + Re(amplitude * shape *
    exp(i phase_k))``, ``phase_k = 2 pi k / n_frames`` (rad), about ``q`` (default the
    reference state), with the control deflections ``controls`` (rad, default zero).
    ``rigid_motion``: ``(rotation, translation)`` (3,) each, real or complex (rad, m;
    :func:`eigenvector_rigid_motion`): every point of frame ``k`` is then also moved by the
    finite rotation of ``Re(amplitude * rotation * exp(i phase_k))`` about the origin of A and
    by ``Re(amplitude * translation * exp(i phase_k))`` (the point data stay those of the body
    frame). ``amplitude`` (default: the largest nodal translation, rigid motion included,
    10 % of the beam's largest extent, or the largest rotation 0.1 rad for a shape without
    translation). The beam carries ``mode_shape_re`` and ``mode_shape_im`` (n, 6) as point
    data."""
    from ..beam import BeamModel, reference_state
    from ..rotation import crv_to_dcm

    beam = model if isinstance(model, BeamModel) else model.beam
    shape = np.asarray(shape)
    if shape.shape != (beam.n_nodes, 6):
        raise ValueError(f"mode_frames: shape must have shape ({beam.n_nodes}, 6) (nodal "
                         f"[R_a, psi]); got {shape.shape}.")
    if not np.all(np.isfinite(shape)):
        raise ValueError("mode_frames: shape has non-finite entries.")
    n_frames = int(n_frames)
    if n_frames < 1:
        raise ValueError(f"mode_frames: n_frames must be >= 1; got {n_frames}.")
    q0 = np.asarray(reference_state(beam) if q is None else q, float)
    if rigid_motion is None:
        rotation = translation = np.zeros(3)
    else:
        rotation, translation = (np.asarray(a) for a in rigid_motion)
        if rotation.shape != (3,) or translation.shape != (3,):
            raise ValueError(f"mode_frames: rigid_motion must be (rotation (3,), translation "
                             f"(3,)); got shapes {rotation.shape}, {translation.shape}.")
        if not (np.all(np.isfinite(rotation)) and np.all(np.isfinite(translation))):
            raise ValueError("mode_frames: rigid_motion has non-finite entries.")
    if amplitude is None:
        moved = shape[:, :3] + translation + np.cross(rotation, q0[:, :3])
        translation_max = np.max(np.abs(moved), initial=0.0)
        rotation_max = max(np.max(np.abs(shape[:, 3:]), initial=0.0),
                           np.max(np.abs(rotation)))
        extent = float(np.max(np.ptp(q0[:, :3], axis=0), initial=0.0)) or 1.0
        if translation_max > 0:
            amplitude = 0.1 * extent / translation_max
        elif rotation_max > 0:
            amplitude = 0.1 / rotation_max
        else:
            raise ValueError("mode_frames: the shape is zero.")
    phases = 2.0 * np.pi * np.arange(n_frames) / n_frames
    frames = []
    for phase in phases:
        qk = q0 + np.real(amplitude * shape * np.exp(1j * phase))
        b = beam_mesh(beam, qk)
        b.point_data["mode_shape_re"] = np.real(shape).astype(float)
        b.point_data["mode_shape_im"] = np.imag(shape).astype(float)
        if isinstance(model, BeamModel) or not model.surfaces:
            frame = {"beam": b}
        else:
            lat = _deformed_lattice(model, qk, controls)
            frame = {"lattice": lattice_mesh(lat, images=images), "beam": b}
        if rigid_motion is not None:
            c = np.asarray(crv_to_dcm(jnp.asarray(np.real(amplitude * rotation
                                                          * np.exp(1j * phase)))))
            t = np.real(amplitude * translation * np.exp(1j * phase))
            for mesh in frame.values():
                mesh.points = mesh.points @ c.T + t
        frames.append(frame)
    return frames, [float(p) for p in phases]


def write_mode_series(directory, model, shape, *, name: str = "mode", q=None, amplitude=None,
                      n_frames: int = 24, images=True, controls=None,
                      rigid_motion=None) -> Path:
    """Write a mode shape as an animated series ``directory/<name>.pvd`` (:func:`mode_frames`;
    the "time" of each frame is its phase in rad, one period). Returns the ``.pvd`` path."""
    frames, phases = mode_frames(model, shape, q=q, amplitude=amplitude, n_frames=n_frames,
                                 images=images, controls=controls, rigid_motion=rigid_motion)
    return write_series(directory, frames, phases, name=name)
