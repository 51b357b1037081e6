"""The vcnode-app server and command line: FastAPI routes, the viser explorer, settings."""
