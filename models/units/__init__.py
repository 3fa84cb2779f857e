"""The co-simulation units as plain Python objects (no FMI): what each FMU facade delegates to."""
