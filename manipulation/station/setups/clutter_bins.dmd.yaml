# The clutter-clearing setup: two bins beside the robot.
- add_model:
    name: bin1
    file: package://manipulation/station/bin.sdf
- add_weld:
    parent: world
    child: bin1::bin_base
    X_PC:
      translation: [-0.145, -0.63, 0.075]
      rotation: !Rpy { deg: [0, 0, 90] }
- add_model:
    name: bin2
    file: package://manipulation/station/bin.sdf
- add_weld:
    parent: world
    child: bin2::bin_base
    X_PC:
      translation: [0.5, -0.1, 0.075]
      rotation: !Rpy { deg: [0, 0, 180] }
