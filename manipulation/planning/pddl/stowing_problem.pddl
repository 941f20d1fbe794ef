; The stowing task (thesis fig. 5-1): the tomato soup can (YCB 005_tomato_soup_can) stands on
; the table; put it on the cabinet's bottom shelf. Both doors are shut, and the arm is not at
; home (it is wherever the last task left it), so the plan must move home and open a door first.
(define (problem stow-soup)
  (:domain stowing)
  (:objects
    soup - item
    table - surface
    left_door right_door - door)
  (:init
    (on soup table)
    (gripper-empty)
    (reachable table))
  (:goal (and (on soup bottom_shelf))))
