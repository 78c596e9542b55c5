"""What a client's 3-D scene shows: the robot (``robot_view``) and the slice of the map beside it
(``map_view``), drawn with viser's scene API from ``app.logic``'s geometry.
"""
