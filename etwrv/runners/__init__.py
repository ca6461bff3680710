"""Running a scenario: in one process (``inprocess``) or as two processes on a CAN bus
(``twoprocess``), the modes (``modes``), the bus (``busconfig``) and controller
(``controlconfig``, ``lqr_design``) configuration they share with the benchmarks and the fault
campaign, and the files of a run (``runfiles``)."""
