"""Datasets: readers for the real 7-Scenes and Oxford RobotCar formats, the
embedded scenes the project generates in those formats, statistics, caches
and the torch datasets."""
