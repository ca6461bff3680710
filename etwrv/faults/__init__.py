"""The fault campaign of ``etwrv faults``: matrix (data), runner, analysis, report."""
