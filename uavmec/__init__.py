"""The `uavmec` command line; the library is the packages model, solvers, drl and studies."""
