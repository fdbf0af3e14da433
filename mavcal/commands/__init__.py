"""One module per ``mavcal`` subcommand; each defines ``command``."""
