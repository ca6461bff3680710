"""What a run leaves, read back: the trace (``trace``), its metrics and exit status
(``metrics``), the bus recording (``buslog``) and its metrics (``busmetrics``), the plots
(``plot``)."""
