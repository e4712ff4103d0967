"""mpcbench: GP-corrected MPC for AUV trajectory tracking, one problem, many backends."""

__version__ = "0.1.0"
__all__ = ["__version__"]
