"""ROS 2 tests of localization.ros (a package, so that its conftest does not shadow tests/conftest.py)."""
