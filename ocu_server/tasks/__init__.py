"""ocu_server.tasks."""
