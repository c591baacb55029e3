"""formation layer of mavformation (docs/architecture.md §1): the affine formation engine, pure and I/O-free.

    design.complete_design(FormationConfig) -> FormationConfig     leaders chosen, graph generated if absent
    shape.build_shape(FormationConfig) -> FormationShape           validated positions, leaders, graph
    stress.build_graph(shape, kind, progress) -> FormationGraph    Ω (or L^s with D), G = -L_ff⁻¹ L_fl
    stress_select.select_stress(positions, edges)                  max-λ_min stress (barrier SDP) or a
                                                                   certificate that none exists
    maneuver.build_maneuver(world, tape, shape, config, motion)    -> Maneuver | ReplanRequest
    certificate.FootprintCertifier(world, centers, offsets, ...)   exact footprint test (docs/algorithms.md
                                                                   §5.4), batched over stations
    trajectory.Maneuver                                            references(σ, σ̇, σ̈), reference_at_time,
                                                                   progress/advance (σ̇ = v(σ) g(e_L))
    control.FormationController(graph, maneuver, control)          stability-checked; per tick:
        state, cmds = ctl.step(state, t_s, positions, velocities, prev_accelerations)   (N, 2) arrays
    control.check_stability / closed_loop_spectral_radius          discrete loop, delay, substeps
    control.derated_gains                                          most stable k_p/4^j, k_v/2^k if unstable
    metrics                                                        δpf, separation, clearance, θ/s∥/s⊥/sc
"""
