"""The map page: a local web server (aiohttp) and its static files (docs/map.md)."""
