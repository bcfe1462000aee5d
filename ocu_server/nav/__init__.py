"""ocu_server.nav."""
