"""Pure math, no I/O: quaternions, the saturating controller, triggering rules, dynamics, mixer, parameters."""
