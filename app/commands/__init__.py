"""One module per vcnode-app subcommand."""
