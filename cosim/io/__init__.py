"""Run files: HDF5 (h5py) with an XDMF sidecar for ParaView."""

from cosim.io.hdf5 import RunWriter, read_run, write_xdmf

__all__ = ["RunWriter", "read_run", "write_xdmf"]
