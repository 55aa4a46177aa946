# Camera presets: image size (px), sensor width (mm) and focal length (mm) give the
# horizontal field of view 2 atan(sensor_width / (2 focal)). "paper" is given by its FOV.
# Cameras on a gimbal give its pitch range (degrees, -90 nadir, 0 horizon); the others are
# body-fixed (nadir only).
paper:
  description: "Lim et al. 2023 simulation camera: 1440 x 1080 px, 90 deg horizontal FOV"
  width: 1440
  height: 1080
  hfov_deg: 90.0
dji-zenmuse-p1-35mm:
  description: "DJI Zenmuse P1, full frame 45 MP, 35 mm lens"
  width: 8192
  height: 5460
  sensor_width_mm: 35.9
  focal_mm: 35.0
sony-rx1r-ii:
  description: "Sony RX1R II (e.g. on eBee X), full frame 42 MP, 35 mm lens"
  width: 7952
  height: 5304
  sensor_width_mm: 35.9
  focal_mm: 35.0
sensefly-soda:
  description: "senseFly S.O.D.A., 1-inch 20 MP, 10.6 mm lens"
  width: 5472
  height: 3648
  sensor_width_mm: 13.2
  focal_mm: 10.6
sony-a6000-16mm:
  description: "Sony a6000 APS-C 24 MP with a 16 mm lens"
  width: 6000
  height: 4000
  sensor_width_mm: 23.5
  focal_mm: 16.0
dji-mavic3e:
  description: "DJI Mavic 3 Enterprise wide camera, 4/3 20 MP, 12.3 mm lens"
  width: 5280
  height: 3956
  sensor_width_mm: 17.3
  focal_mm: 12.3
  # gimbal pitch range of the aircraft (DJI WPML common elements: M3E [-90, 35]);
  # dji_wpml: the WPML drone / payload enums to write (io/wpml.py DJI_DRONES)
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 35.0
  dji_wpml: m3e
dji-phantom4-rtk:
  description: "DJI Phantom 4 RTK, 1-inch 20 MP, 8.8 mm lens (gimbal -90..+30 deg; no WPML: fly it with Litchi or GS RTK)"
  width: 5472
  height: 3648
  sensor_width_mm: 13.2
  focal_mm: 8.8
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 30.0
dji-m30-wide:
  description: "DJI Matrice 30 wide camera, 1/2-inch 12 MP, 4.5 mm lens (gimbal -120..+45 deg)"
  width: 4000
  height: 3000
  sensor_width_mm: 6.4
  focal_mm: 4.5
  gimbal_pitch_min_deg: -120.0
  gimbal_pitch_max_deg: 45.0
  dji_wpml: m30
