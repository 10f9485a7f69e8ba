"""HTTP and WebSocket routes, one module per resource; thin: they call ``clp`` and the sessions."""
