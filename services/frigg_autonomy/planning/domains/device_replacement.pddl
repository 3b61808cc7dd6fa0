; Device replacement on the seafloor with a manipulator: thesis section 7.1.2 (tables 7.3 and 7.4).
; Actions Approach, PickUp, PutDown, Install, Switch. The subsea system must be shut down (valve off)
; before the old device is removed and the new one installed, and turned back on afterwards; the valve
; is switched with a tool; the manipulator holds one item at a time; Install removes the old device and
; installs the new one in one action, leaving the old device in the manipulator.
;
; Choices where the thesis is silent:
; - Approach names the thing approached, as table 7.3 prints it (Approach(tool), Approach(valve), ...):
;   the vehicle moves to the place where that thing lies. Places are objects; ?from is there only to
;   delete the old position.
; - Items can be set down only on a storage place (the tool stand), not at the valve or at the device
;   receptacle. Table 7.3 puts every item down where the tool is kept; with put-down allowed anywhere
;   there is a 16-step plan (leave the tool at the valve), so the thesis's model must restrict it too,
;   and this restriction makes table 7.3's 18 steps the only optimal plan.
; - Switch is one action that toggles the valve between the constants on and off; Install needs the
;   valve that isolates the device's place to be off. Only a loose item can be picked up, so the
;   installed old device is not simply lifted off.
; - Plain STRIPS with typing and constants (no negative preconditions or equality), so pyperplan 2.1
;   reads it too.
(define (domain rov-device-replacement)
  (:requirements :strips :typing)
  (:types thing place valve-state - object
          item valve - thing
          tool device - item)
  (:constants on off - valve-state)
  (:predicates
    (rov-at ?p - place)
    (at ?x - thing ?p - place)
    (holding ?i - item)
    (hand-empty)
    (loose ?i - item)
    (installed ?d - device)
    (storage ?p - place)
    (isolates ?v - valve ?p - place)
    (valve-state ?v - valve ?s - valve-state)
    (toggle ?from ?to - valve-state))

  (:action approach
    :parameters (?x - thing ?from ?to - place)
    :precondition (and (rov-at ?from) (at ?x ?to))
    :effect (and (rov-at ?to) (not (rov-at ?from))))

  (:action pickup
    :parameters (?i - item ?p - place)
    :precondition (and (rov-at ?p) (at ?i ?p) (loose ?i) (hand-empty))
    :effect (and (holding ?i) (not (at ?i ?p)) (not (hand-empty))))

  (:action putdown
    :parameters (?i - item ?p - place)
    :precondition (and (rov-at ?p) (storage ?p) (holding ?i))
    :effect (and (at ?i ?p) (hand-empty) (not (holding ?i))))

  (:action install
    :parameters (?old ?new - device ?p - place ?v - valve)
    :precondition (and (rov-at ?p) (at ?old ?p) (installed ?old) (holding ?new)
                       (isolates ?v ?p) (valve-state ?v off))
    :effect (and (installed ?new) (at ?new ?p) (holding ?old) (loose ?old)
                 (not (installed ?old)) (not (at ?old ?p)) (not (holding ?new)) (not (loose ?new))))

  (:action switch
    :parameters (?v - valve ?from ?to - valve-state ?t - tool ?p - place)
    :precondition (and (rov-at ?p) (at ?v ?p) (holding ?t) (valve-state ?v ?from) (toggle ?from ?to))
    :effect (and (valve-state ?v ?to) (not (valve-state ?v ?from)))))
