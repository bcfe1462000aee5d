"""ocu_server.api."""
