# A logic block of 10^9 inputs: past the most a block may have (1000).
gflow: 1
blocks:
  ref: {type: step}
  all: {type: logic, function: and, n: 1000000000}
wires:
  - ref.y -> all.u1
