"""The CAN layer shared by both processes: the DBC, the compiled fast codec, the bus adapter."""
