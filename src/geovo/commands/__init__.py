"""One module per `geovo` sub-command: argument parsing only, work done by the library."""
