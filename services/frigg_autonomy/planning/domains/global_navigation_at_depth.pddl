; Thesis section 7.1.1, the variant in the text after the settings: "if the ROV starts above the seafloor,
; it does not need Descent", read as the ROV starting at the target's depth, so that algorithm 7 gives it
; the target's vertical symbol V2 instead of V1. The optimal plan has five steps:
; Launch, Transit (H1, H2), Operation, Transit (H2, H3), Descent (V2, V3).
(define (problem global-navigation-at-depth)
  (:domain rov-global-navigation)
  (:objects rov - vehicle
            target - site
            h1 h2 h3 - hpos
            v2 v3 - vpos)
  (:init (hloc rov h1) (vloc rov v2)
         (hloc target h2) (vloc target v2)
         (not-started rov) (not-finished target)
         (hroute h1 h2) (hroute h2 h3) (vroute v2 v3))
  (:goal (and (hloc rov h3) (vloc rov v3) (started rov) (finished target))))
