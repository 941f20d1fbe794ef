; The clutter-clearing problem: the six YCB objects of the thesis lie in bin1; move them all to
; bin2. Object names are short for the YCB models: cracker 003_cracker_box, sugar 004_sugar_box,
; soup 005_tomato_soup_can, mustard 006_mustard_bottle, gelatin 009_gelatin_box,
; meat 010_potted_meat_can.
(define (problem clear-bin1)
  (:domain clutter)
  (:objects
    cracker sugar soup mustard gelatin meat - item
    bin1 bin2 - surface)
  (:init
    (on cracker bin1) (on sugar bin1) (on soup bin1)
    (on mustard bin1) (on gelatin bin1) (on meat bin1)
    (gripper-empty))
  (:goal (and
    (on cracker bin2) (on sugar bin2) (on soup bin2)
    (on mustard bin2) (on gelatin bin2) (on meat bin2))))
