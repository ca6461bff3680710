"""The project's CAN database, etwrv.dbc, shipped as package data (etwrv_can.data;
etwrv_can.dbc is the module that loads it)."""
