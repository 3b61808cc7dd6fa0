; Thesis section 7.1.1, table 7.1: the ROV on the surface away from the operation site, the target on the
; seafloor at a depth different from start and end, the end on the surface away from the target.
; Initial state (H1, ROV), (V1, ROV), (H2, Target), (V2, Target), (NotStart, ROV), (NotFinish, Target);
; the legs of the mission as static routes (see the domain); goals (H3, ROV), (V3, ROV), (Start, ROV),
; (Finish, Target). The optimal plan has six steps:
; Launch, Descent (V1, V2), Transit (H1, H2), Operation, Transit (H2, H3), Descent (V2, V3).
(define (problem global-navigation-table-7-1)
  (:domain rov-global-navigation)
  (:objects rov - vehicle
            target - site
            h1 h2 h3 - hpos
            v1 v2 v3 - vpos)
  (:init (hloc rov h1) (vloc rov v1)
         (hloc target h2) (vloc target v2)
         (not-started rov) (not-finished target)
         (hroute h1 h2) (hroute h2 h3) (vroute v1 v2) (vroute v2 v3))
  (:goal (and (hloc rov h3) (vloc rov v3) (started rov) (finished target))))
