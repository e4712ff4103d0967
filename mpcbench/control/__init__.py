"""The closed loop: controllers (PID, MPC, GP-MPC), the simulator, metrics, PID tuning and one configured run."""
