msx_format: dish
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
center_px: [160.25, 128.5]
radius_px: 100.0
diameter_mm: 85.0
image_size: [320, 256]
quality: 0.875
method: hough+edge-fit
source: golden.mp4
