"""The fitted network as a nonlinear controller: simulation, range, switching."""
