"""Files: case definitions (TOML), saved results (npz + JSON metadata), ParaView output.

``load_case(path)`` builds an :class:`~jaxsharp.coupled.AeroelasticModel` from a TOML case file
(format: :mod:`jaxsharp.io._toml`); the shipped examples are ``jaxsharp.cases.case_file("hale")``
and ``case_file("patil-wing")``. ``save(path, result, model=)`` / ``load(path)`` write and read
any result object (trim, linear model, eigen-analysis, time history) losslessly with the jaxsharp
version and the model's hash; ``export_mat`` writes a linear model for MATLAB. ParaView output
(VTU/PVD through meshio): ``lattice_mesh``, ``wake_mesh``, ``beam_mesh``, ``state_meshes``,
``history_frames``, ``write_series``; mode shapes: ``mode_frames``, ``write_mode_series``,
``eigenvector_shape``, ``eigenvector_rigid_motion``.
"""

from ._results import FORMAT as FORMAT
from ._results import FORMAT_VERSION as FORMAT_VERSION
from ._results import export_mat as export_mat
from ._results import load as load
from ._results import model_hash as model_hash
from ._results import read_metadata as read_metadata
from ._results import save as save
from ._toml import CaseFile as CaseFile
from ._toml import is_case_file as is_case_file
from ._toml import load_case as load_case
from ._toml import read_case as read_case
from ._vtk import beam_mesh as beam_mesh
from ._vtk import eigenvector_rigid_motion as eigenvector_rigid_motion
from ._vtk import eigenvector_shape as eigenvector_shape
from ._vtk import history_frames as history_frames
from ._vtk import lattice_mesh as lattice_mesh
from ._vtk import mode_frames as mode_frames
from ._vtk import model_meshes as model_meshes
from ._vtk import pressure_jump as pressure_jump
from ._vtk import state_meshes as state_meshes
from ._vtk import wake_mesh as wake_mesh
from ._vtk import write_meshes as write_meshes
from ._vtk import write_mode_series as write_mode_series
from ._vtk import write_series as write_series
from ._vtk import write_vtu as write_vtu
