"""Exporters: runs -> peers' formats (LeRobot datasets), the reverse of multinet.importers."""
