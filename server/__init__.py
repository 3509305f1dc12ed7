"""OHRC DEM Studio web application: settings, catalog database, ingestion, REST routes."""
