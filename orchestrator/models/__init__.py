"""The models of one cell: the dry solid cell, the 3D coupled FSI run and the slice model."""
