"""Run files: HDF5 (h5py) with XDMF sidecars for ParaView; checkpoints as trees of arrays."""

from cosim.io.checkpoint import CheckpointError, read_tree, write_tree
from cosim.io.hdf5 import RunWriter, is_run_file, read_run, write_xdmf
from cosim.io.xdmf import sidecar_paths, write_sidecars

__all__ = ["RunWriter", "read_run", "write_xdmf", "is_run_file", "write_sidecars", "sidecar_paths",
           "CheckpointError", "write_tree", "read_tree"]
