"""The operator's console: a Textual client of the fleet service (``dls gcs``)."""
