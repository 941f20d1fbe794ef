# The robot: the iiwa on its base at the world origin, the WSG on its flange (6.881 mount).
directives:
- add_model:
    name: iiwa
    file: package://manipulation/iiwa/iiwa7.sdf
- add_weld:
    parent: world
    child: iiwa::iiwa_link_0
- add_model:
    name: wsg
    file: package://manipulation/wsg/schunk_wsg_50.sdf
- add_weld:
    parent: iiwa::iiwa_link_7
    child: wsg::body
    X_PC:
      translation: [0, 0, 0.114]
      rotation: !Rpy { deg: [90, 0, 90] }
