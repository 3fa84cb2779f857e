"""Sample bodies made by scripts at build time (a build configuration names the script as its mesh)."""
