image_width: 640
image_height: 480
camera_name: stereodist/left
camera_matrix:
  rows: 3
  cols: 3
  data: [349.2, 0.0, 321.4, 0.0, 349.9, 238.3, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.342, 0.121, 0.00028, -0.00019, -0.0125]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.9997851486872926, -0.016465784550523416, 0.01259104457398391, 0.016491987998321727, 0.9998620372100557, -0.00198012070852413, -0.012556703237375597, 0.0021873466329910846, 0.999918769060025]
projection_matrix:
  rows: 3
  cols: 4
  data: [290.7491772991178, 0.0, 305.1711883544922, 0.0, 0.0, 290.7491772991178, 240.20753479003906, 0.0, 0.0, 0.0, 1.0, 0.0]
