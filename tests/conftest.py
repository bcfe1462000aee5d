"""Shared pytest set-up: the live-server and browser fixtures are plugins, so each
session-scoped fixture (one server, one Chromium) exists once for the whole run."""

pytest_plugins = ["server_fixture", "browser_fixture"]
