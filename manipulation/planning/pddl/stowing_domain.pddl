; The stowing task of thesis fig. 5-1, as a STRIPS domain: pick up an object from a surface
; and place it on a shelf of the cabinet, opening a cabinet door first when the shelves are shut.
;
; The action names are the behaviours' names (pick -> Pick, place -> Place, open-door ->
; OpenDoor, move-home -> MoveHome) and the predicates the conditions' names (on -> On,
; holding -> Holding, gripper-empty -> GripperEmpty, door-open -> DoorOpen,
; reachable -> Reachable, at-home -> AtHome); `manipulation.planning.strips` does the renaming.
;
; Plain STRIPS (what pyperplan reads) has no "if the surface is behind a closed door" test, so
; the cabinet's three shelves are constants of the domain and opening either door makes all of
; them reachable: each door uncovers one half of every shelf. The table is reachable from the
; start (the problem says so). The shelves are the carcass's floor and its two shelf plates
; (`bottom`, `shelf_lower`, `shelf_upper` in manipulation/models/station/cabinet.sdf).
(define (domain stowing)
  (:requirements :strips :typing)
  (:types item surface door)
  (:constants bottom_shelf middle_shelf top_shelf - surface)
  (:predicates
    (on ?o - item ?s - surface)     ; the object rests on the surface
    (holding ?o - item)             ; the object is in the gripper
    (gripper-empty)
    (door-open ?d - door)
    (reachable ?s - surface)        ; the arm can get at the surface (not shut in the cabinet)
    (at-home))                      ; the arm is in its home configuration

  ; Grasp the object and lift it off the surface. The arm leaves home.
  (:action pick
    :parameters (?o - item ?s - surface)
    :precondition (and (on ?o ?s) (gripper-empty) (reachable ?s))
    :effect (and (holding ?o)
                 (not (on ?o ?s)) (not (gripper-empty)) (not (at-home))))

  ; Set the held object down on the surface and let go.
  (:action place
    :parameters (?o - item ?s - surface)
    :precondition (and (holding ?o) (reachable ?s))
    :effect (and (on ?o ?s) (gripper-empty)
                 (not (holding ?o)) (not (at-home))))

  ; Pull a door open by its handle. The door-opening motion starts from home, and needs the
  ; gripper free to hold the handle.
  (:action open-door
    :parameters (?d - door)
    :precondition (and (gripper-empty) (at-home))
    :effect (and (door-open ?d)
                 (reachable bottom_shelf) (reachable middle_shelf) (reachable top_shelf)
                 (not (at-home))))

  ; Drive the arm back to its home configuration, whatever it holds.
  (:action move-home
    :parameters ()
    :precondition (and)
    :effect (and (at-home))))
