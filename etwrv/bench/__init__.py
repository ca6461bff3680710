"""The benchmarks of ``etwrv bench``: the suite (``suite``), the numpy reference step
(``reference``), our code's share of a lockstep cycle (``appwork``), the raw echo and publisher
helper processes (``echo``), the real-time loops (``realtime``), and the allocation and numpy
probes (``alloc``) that the suite and tests/test_allocation.py share."""
