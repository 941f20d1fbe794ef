# The 6.881 workstation: the table (top 12.7 mm below the robot base) and the three-shelf
# cabinet across it, doors facing the robot.
- add_model:
    name: table
    file: package://manipulation/station/table.sdf
- add_weld:
    parent: world
    child: table::table_top
    X_PC:
      translation: [0.3257, 0, -0.0127]
- add_model:
    name: cabinet
    file: package://manipulation/station/cabinet.sdf
- add_weld:
    parent: world
    child: cabinet::cabinet_body
    X_PC:
      translation: [0.9057, 0, 0.4148]
      rotation: !Rpy { deg: [0, 0, 180] }
