"""Other formats in and out: importers that write another recording as a session."""
