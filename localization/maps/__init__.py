"""The maps the package ships, in ROS map_server format, and the script that draws them.

``basement_loop.yaml`` and ``basement_loop.png`` are package data, found by name on the map search path
(:data:`localization.map_search.PROJECT_MAPS_DIR`); :mod:`~localization.maps.draw_basement_loop` draws them.
"""
