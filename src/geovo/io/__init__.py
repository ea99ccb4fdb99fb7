"""Readers and writers: poses (KITTI/TUM), timestamps, GPS (GPX/NMEA/CSV), datasets."""
