%YAML 1.2
---
image_width: 1600
image_height: 1200
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1440., 0., 806.79999999999995, 0., 1440., 595.39999999999998,
       0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.22, 0.050000000000000003, 0.00059999999999999995,
       -0.00040000000000000002, 0. ]
