"""The web application: the FastAPI app factory and its lifespan (:mod:`server.web.app`),
the routers, the request and response models, the middleware, the recognition
worker processes and the app in a background thread (:mod:`server.web.live`).

Depends on :mod:`server.game` and :mod:`server.viewer`; neither imports it.
"""
