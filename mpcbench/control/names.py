"""The controller names (spec section 11), in report order; importing this loads nothing heavy."""

CONTROLLER_NAMES = ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")
