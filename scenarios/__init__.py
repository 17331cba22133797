"""Scenario files shipped with crowdnav-mz (TOML data; load them with ``crowdnav_mz.load_scenario``)."""
