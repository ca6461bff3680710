"""The plant emulator: nonlinear vehicle dynamics, drive and IMU models, and their CAN ends."""
