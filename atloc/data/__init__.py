"""Datasets: readers for the real 7-Scenes, Oxford RobotCar and Cambridge
Landmarks formats, the embedded scenes the project generates in those formats,
statistics, caches and the torch datasets."""
