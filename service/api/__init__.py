"""railquake's HTTP API (FastAPI): studies, motions, results queries, health and the dashboard.

``create_app()`` in :mod:`service.api.app` builds the application; ``railquake serve`` runs it.
"""
