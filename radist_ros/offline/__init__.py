"""
After the flight, from files: replay of bags, its analysis and report, the simulator, photos.

May import the core and :mod:`radist_ros.bags`, never rclpy. The public API is the modules
below; none is imported until used (the report brings in matplotlib).
"""

__all__ = [
    'replay',    # bags through the pipeline; summary, table, report, results bag; many bags
    'engines',   # where many bags run: this machine's process pool or a Dask cluster
    'sources',   # a bag's path or URL, its local copy, its fingerprint (resume)
    'fleet',     # each camera's distortion across the flights of a multi-bag replay
    'analysis',  # post-flight: every pair kept, strips and flight estimated, report data
    'report_data',  # what the report draws: plain data, light to send to a plot worker
    'plots',     # the report's matplotlib SVGs, here or in worker processes
    'report',    # renders the report: one self-contained HTML
    'simulate',  # a rendered strip with known distortion, written as a bag with its truth
    'geotag',    # geotagged photos (EXIF, XMP) to intrinsics, ENU poses and a bag
    'table',     # kappa1 from a continuous relative orientation table (Duan Table I)
]
