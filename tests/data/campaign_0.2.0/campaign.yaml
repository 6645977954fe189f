runs: 2
nominal_share: 0.0
faults: {efficiency: [0.3, 0.3]}
onset: [0.2, 0.3]
seed: 4
base:
  duration: 0.5
  monitor: {floor: 0.05, isolator: {horizon: 0.2}, observe: true}
