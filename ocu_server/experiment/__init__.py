"""ocu_server.experiment."""
