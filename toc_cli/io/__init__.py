"""Files: the HDF5 result, the JSON summary, their metadata, and the replay of a stored result."""
