"""The controller names (spec section 11), in report order; importing this loads nothing heavy."""

CONTROLLER_NAMES = ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")
GP_CONTROLLERS = CONTROLLER_NAMES[2:4]   # offline-gp-mpc, online-gp-mpc: the ones with a support size M
