"""What a run leaves on disk: history rows, summary figures and plots, energies, VTU series."""
