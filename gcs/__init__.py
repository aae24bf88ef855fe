"""The operator's side: the ``dls`` command line, pictures of shows, and (later) the Textual GCS."""
