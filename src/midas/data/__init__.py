"""Trajectory data: the HDF5 shard format, its writer and readers, generation with the simulator and the
importer for the released VIMA dataset. See docs/data.md for the schema and the resume semantics."""
