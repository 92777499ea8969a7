"""Code shared by both layers: argument validation and the process's memory settings."""
