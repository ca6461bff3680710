"""Offline design sweeps behind figures in the docs (``python -m etwrv.sweeps.NAME``)."""
