"""The project's CAN database, etwrv.dbc, shipped as package data (etwrv_can.dbc)."""
