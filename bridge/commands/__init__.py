"""Sub-commands of the `tiltrotor` command line, one module each."""
