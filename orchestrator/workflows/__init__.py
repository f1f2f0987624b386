"""What users run: one scene at its fidelity, sweeps (pool or Dask), reports and the CLI."""
