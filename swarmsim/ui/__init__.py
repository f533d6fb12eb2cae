"""What users run and see: the command lines, the Rerun recording, progress and figures."""
