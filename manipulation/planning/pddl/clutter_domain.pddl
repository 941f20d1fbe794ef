; Clutter clearing (thesis fig. 3-4) as a STRIPS domain: move objects from one bin to another,
; one at a time. The actions are the behaviours' Pick and Place (`manipulation.planning.strips`
; renames pick -> Pick, place -> Place, and the predicates on -> On, holding -> Holding,
; gripper-empty -> GripperEmpty). Bins have no doors, so every surface is always reachable.
(define (domain clutter)
  (:requirements :strips :typing)
  (:types item surface)
  (:predicates
    (on ?o - item ?s - surface)
    (holding ?o - item)
    (gripper-empty))

  (:action pick
    :parameters (?o - item ?s - surface)
    :precondition (and (on ?o ?s) (gripper-empty))
    :effect (and (holding ?o) (not (on ?o ?s)) (not (gripper-empty))))

  (:action place
    :parameters (?o - item ?s - surface)
    :precondition (and (holding ?o))
    :effect (and (on ?o ?s) (gripper-empty) (not (holding ?o)))))
