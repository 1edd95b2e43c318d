"""Demonstrations: collection (robomimic HDF5), multi-view rendering from saved states, training datasets."""
