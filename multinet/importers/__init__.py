"""Importers: recordings from other tools (DonkeyCar tubs, ROS bags) -> multinet runs."""
