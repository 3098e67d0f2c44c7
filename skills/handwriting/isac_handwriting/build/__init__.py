"""The offline builders' shared steps (see :mod:`isac_handwriting.build.taught`)."""
