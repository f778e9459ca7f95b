# Ten routes of the evaluation set covering all five abilities (two each), for quick
# checks and the paper's Dev10-style ablations. Entries are copies of eval.yaml's.
name: dev10
routes:
  - {id: 1000, scenario: MergerIntoSlowTraffic, seed: 1000, weather: 0}  # Merging
  - {id: 1033, scenario: SignalizedJunctionLeftTurn, seed: 1033, weather: 3}  # Merging
  - {id: 1050, scenario: ConstructionObstacle, seed: 1050, weather: 0}  # Overtaking
  - {id: 1061, scenario: ParkedObstacleTwoWays, seed: 1061, weather: 1}  # Overtaking
  - {id: 1083, scenario: HardBreakRoute, seed: 1083, weather: 3}  # Emergency_Brake
  - {id: 1094, scenario: DynamicObjectCrossing, seed: 1094, weather: 4}  # Emergency_Brake
  - {id: 1122, scenario: YieldToEmergencyVehicle, seed: 1122, weather: 2}  # Give_Way
  - {id: 1133, scenario: InvadingTurn, seed: 1133, weather: 3}  # Give_Way
  - {id: 1144, scenario: VanillaSignalizedTurnEncounterRedLight, seed: 1144, weather: 4}  # Traffic_Signs
  - {id: 1150, scenario: VanillaNonSignalizedTurnEncounterStopsign, seed: 1150, weather: 0}  # Traffic_Signs
