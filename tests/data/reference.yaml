generated: '2026-12-22'
commit: d87a262
regenerate: PYTHONPATH=build/python /usr/bin/python3 tests/data/regenerate.py
machine: x86-64 with AVX-512F and AVX-512VL, built with -march=native (FIBER_NATIVE=ON)
energy_tolerance: 1.0e-12
note: the checksums hold on the machine and build named here; the energies and virial within energy_tolerance (relative)
  everywhere
cases:
  a20-dense:
    description: '150 fibers, alpha 20, rho 0.23 (about 4.6/alpha), seed 1, 200 FIRE steps: the half list''s Dense
      sums at one thread'
    nodes: 3000
    observables:
      threads1:
        forces_sha256: 644d3473dd801a02cbf0a6beaedc42ef4fa330d1fb0d716ba4fa3717751e5160
        stretch: 0.025669012257271886
        bend: 0.47020469734654435
        contact: 0.12085617207465456
        virial:
        - - 1.946024512775719
          - 0.06333546962094662
          - 0.008730577703217342
        - - 0.06333546962094654
          - 2.12569382449653
          - 0.36767966892198933
        - - 0.00873057770321744
          - 0.36767966892198933
          - 1.8215459826134481
      threads2:
        forces_sha256: 644d3473dd801a02cbf0a6beaedc42ef4fa330d1fb0d716ba4fa3717751e5160
        stretch: 0.025669012257271886
        bend: 0.47020469734654435
        contact: 0.12085617207465456
        virial:
        - - 1.946024512775719
          - 0.06333546962094662
          - 0.008730577703217342
        - - 0.06333546962094654
          - 2.12569382449653
          - 0.36767966892198933
        - - 0.00873057770321744
          - 0.36767966892198933
          - 1.8215459826134481
    trajectories:
      quench-300-threads1:
        positions_sha256: 0ab2da8039aa2153b2c84eb5dd93881b6b7dc2e4a9cdf1caa66f7895dd884dca
        velocities_sha256: 102f7c80f8aedaef2553cb9231ac14d6e5f7937ffb259fea6525fc9615fad561
      quench-300-threads2:
        positions_sha256: 0ab2da8039aa2153b2c84eb5dd93881b6b7dc2e4a9cdf1caa66f7895dd884dca
        velocities_sha256: 102f7c80f8aedaef2553cb9231ac14d6e5f7937ffb259fea6525fc9615fad561
      quench-300-threads2-shared:
        positions_sha256: 0ab2da8039aa2153b2c84eb5dd93881b6b7dc2e4a9cdf1caa66f7895dd884dca
        velocities_sha256: 102f7c80f8aedaef2553cb9231ac14d6e5f7937ffb259fea6525fc9615fad561
      fire-300-threads1:
        positions_sha256: 5e646b55a2b215176227514daf16e8e58f9df438ad73f302e8da677c7321c160
        velocities_sha256: 12029cf358c26d881f5d29250618a23ef229800e461f0e327402f9fc5dce2778
      fire-300-threads2:
        positions_sha256: 5e646b55a2b215176227514daf16e8e58f9df438ad73f302e8da677c7321c160
        velocities_sha256: 12029cf358c26d881f5d29250618a23ef229800e461f0e327402f9fc5dce2778
      fire-300-threads2-shared:
        positions_sha256: 5e646b55a2b215176227514daf16e8e58f9df438ad73f302e8da677c7321c160
        velocities_sha256: 12029cf358c26d881f5d29250618a23ef229800e461f0e327402f9fc5dce2778
  a20-sparse:
    description: '150 fibers, alpha 20, rho 0.115, seed 2, 200 FIRE steps: PerBlock sums'
    nodes: 3000
    observables:
      threads1:
        forces_sha256: d14444e7a78acee44c58e4956a7a5c0e0bea47abce8071a91058cf68abee60c0
        stretch: 0.0007368233832705522
        bend: 0.04401475867285197
        contact: 0.003781773217355709
        virial:
        - - 0.20296899447619465
          - -0.03063624664004258
          - -0.026348706161539476
        - - -0.030636246640042587
          - 0.16259670459971598
          - -0.055899944148152095
        - - -0.02634870616153946
          - -0.055899944148152095
          - 0.209003841192599
      threads2:
        forces_sha256: d14444e7a78acee44c58e4956a7a5c0e0bea47abce8071a91058cf68abee60c0
        stretch: 0.0007368233832705522
        bend: 0.04401475867285197
        contact: 0.003781773217355709
        virial:
        - - 0.20296899447619465
          - -0.03063624664004258
          - -0.026348706161539476
        - - -0.030636246640042587
          - 0.16259670459971598
          - -0.055899944148152095
        - - -0.02634870616153946
          - -0.055899944148152095
          - 0.209003841192599
    trajectories:
      quench-300-threads1:
        positions_sha256: 9178039e8c960e720e8e8f832a90e0107549154e729fe47fbde241e2816b9d7b
        velocities_sha256: ae1227b8bbeee11d39a31f7f3fc1be1c1a28992c20d4b8fb931de3472d7455ed
      quench-300-threads2:
        positions_sha256: 9178039e8c960e720e8e8f832a90e0107549154e729fe47fbde241e2816b9d7b
        velocities_sha256: ae1227b8bbeee11d39a31f7f3fc1be1c1a28992c20d4b8fb931de3472d7455ed
      quench-300-threads2-shared:
        positions_sha256: 9178039e8c960e720e8e8f832a90e0107549154e729fe47fbde241e2816b9d7b
        velocities_sha256: ae1227b8bbeee11d39a31f7f3fc1be1c1a28992c20d4b8fb931de3472d7455ed
      fire-300-threads1:
        positions_sha256: 15cba43fa851a42fcd2e03178256c727412a9f39e2064e2092b2707c8d22091e
        velocities_sha256: 6be10c23969cf4b541edb1264bb3bf1e7aaf253229d8f863110f83acfad9a4dd
      fire-300-threads2:
        positions_sha256: 15cba43fa851a42fcd2e03178256c727412a9f39e2064e2092b2707c8d22091e
        velocities_sha256: 6be10c23969cf4b541edb1264bb3bf1e7aaf253229d8f863110f83acfad9a4dd
      fire-300-threads2-shared:
        positions_sha256: 15cba43fa851a42fcd2e03178256c727412a9f39e2064e2092b2707c8d22091e
        velocities_sha256: 6be10c23969cf4b541edb1264bb3bf1e7aaf253229d8f863110f83acfad9a4dd
  a10-sheared:
    description: '300 fibers, alpha 10, rho 0.3, seed 3, sheared by 0.2 in xy, 100 FIRE steps: the triclinic minimum
      image'
    nodes: 3000
    observables:
      threads1:
        forces_sha256: c068e58544e2c1eb8ff7204d52f12c18f345b2541c42c255679607a70e66bf8f
        stretch: 0.10278098829541782
        bend: 0.6847068806118892
        contact: 0.3881788416691367
        virial:
        - - 3.7198608468407652
          - 0.0969516315047492
          - -0.15947112142398678
        - - 0.09695163150474936
          - 4.618400397514725
          - -0.44935970652470364
        - - -0.15947112142398695
          - -0.4493597065247038
          - 5.048020405404815
      threads2:
        forces_sha256: c068e58544e2c1eb8ff7204d52f12c18f345b2541c42c255679607a70e66bf8f
        stretch: 0.10278098829541782
        bend: 0.6847068806118892
        contact: 0.3881788416691367
        virial:
        - - 3.7198608468407652
          - 0.0969516315047492
          - -0.15947112142398678
        - - 0.09695163150474936
          - 4.618400397514725
          - -0.44935970652470364
        - - -0.15947112142398695
          - -0.4493597065247038
          - 5.048020405404815
  a50-large:
    description: '2700 fibers, alpha 50, rho 0.09, seed 4 (135000 nodes, above kLargeNetworkNodes: the full list
      and prefetching at one thread), no relaxation'
    nodes: 135000
    observables:
      threads1:
        forces_sha256: a39992cefd71d0321983b069d9eb9cda02c7cb5eaa28f1e83daae8e874af5ae7
        stretch: 1.125501848453452e-24
        bend: 6.410228453294474e-24
        contact: 1095.5435071041547
        virial:
        - - 1106.4298155523682
          - -2.148437854273623
          - -2.256295922135925
        - - -2.1484378542736198
          - 1119.3022460065654
          - 6.2822058220431645
        - - -2.2562959221359247
          - 6.282205822043168
          - 1091.526318807864
      threads2:
        forces_sha256: a39992cefd71d0321983b069d9eb9cda02c7cb5eaa28f1e83daae8e874af5ae7
        stretch: 1.125501848453452e-24
        bend: 6.410228453294474e-24
        contact: 1095.5435071041547
        virial:
        - - 1106.4298155523682
          - -2.148437854273623
          - -2.256295922135925
        - - -2.1484378542736198
          - 1119.3022460065654
          - 6.2822058220431645
        - - -2.2562959221359247
          - 6.282205822043168
          - 1091.526318807864
