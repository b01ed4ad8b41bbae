//! The peer-lock property (`peer_rule/mod.rs`) over seeded random (sender, datagram)
//! sequences: the same harness the cargo-fuzz target `udp_peer` runs, here without nightly so
//! CI checks it on every run.

mod peer_rule;

/// xorshift64*: deterministic, so a failure names a seed that reproduces it.
fn bytes(seed: u64, n: usize) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 56) as u8
        })
        .collect()
}

#[test]
fn the_peer_never_moves_to_a_sender_without_a_valid_frame() {
    let mut total = [peer_rule::Summary::default(); 3];
    for seed in 0..30_000u64 {
        let data = bytes(seed, 64 + (seed as usize % 7) * 96);
        let r = std::panic::catch_unwind(|| peer_rule::run(&data));
        let Ok(s) = r else {
            panic!("seed {seed} broke the peer property");
        };
        let t = &mut total[usize::from(s.mode)];
        t.mode = s.mode;
        t.attacker_datagrams += s.attacker_datagrams;
        t.autopilot_peer_steps += s.autopilot_peer_steps;
        t.attacker_peer_steps += s.attacker_peer_steps;
        t.refused += s.refused;
        t.moves += s.moves;
    }
    println!("per mode (none, required, optional): {total:#?}");
    // Not vacuous: attackers sent, the autopilot held the lock, and where attackers can get a
    // frame past the signature policy (no signing, optional signing) the lock refused them.
    for t in &total {
        assert!(t.attacker_datagrams > 10_000, "{t:?}");
        assert!(t.autopilot_peer_steps > 10_000, "{t:?}");
    }
    assert!(
        total[0].refused > 1_000 && total[2].refused > 1_000,
        "{total:?}"
    );
    // With signing required no attacker was ever the peer; without signing, forged frames from
    // an attacker take the lock only where the rule allows (first sender, or a silent peer).
    assert_eq!(total[1].attacker_peer_steps, 0, "{:?}", total[1]);
    assert!(total[0].attacker_peer_steps > 0, "{:?}", total[0]);
}
