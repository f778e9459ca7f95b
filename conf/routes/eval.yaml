# The embedded evaluation set: every scenario type, five seeded variants each, fixed
# forever (never regenerate: results are only comparable on the same routes).
# id = 1000 + 10 * type + variant; seed = id; weather = variant (five looks).
name: eval
routes:
  # Merging
  - {id: 1000, scenario: MergerIntoSlowTraffic, seed: 1000, weather: 0}
  - {id: 1001, scenario: MergerIntoSlowTraffic, seed: 1001, weather: 1}
  - {id: 1002, scenario: MergerIntoSlowTraffic, seed: 1002, weather: 2}
  - {id: 1003, scenario: MergerIntoSlowTraffic, seed: 1003, weather: 3}
  - {id: 1004, scenario: MergerIntoSlowTraffic, seed: 1004, weather: 4}
  - {id: 1010, scenario: HighwayCutIn, seed: 1010, weather: 0}
  - {id: 1011, scenario: HighwayCutIn, seed: 1011, weather: 1}
  - {id: 1012, scenario: HighwayCutIn, seed: 1012, weather: 2}
  - {id: 1013, scenario: HighwayCutIn, seed: 1013, weather: 3}
  - {id: 1014, scenario: HighwayCutIn, seed: 1014, weather: 4}
  - {id: 1020, scenario: EnterActorFlow, seed: 1020, weather: 0}
  - {id: 1021, scenario: EnterActorFlow, seed: 1021, weather: 1}
  - {id: 1022, scenario: EnterActorFlow, seed: 1022, weather: 2}
  - {id: 1023, scenario: EnterActorFlow, seed: 1023, weather: 3}
  - {id: 1024, scenario: EnterActorFlow, seed: 1024, weather: 4}
  - {id: 1030, scenario: SignalizedJunctionLeftTurn, seed: 1030, weather: 0}
  - {id: 1031, scenario: SignalizedJunctionLeftTurn, seed: 1031, weather: 1}
  - {id: 1032, scenario: SignalizedJunctionLeftTurn, seed: 1032, weather: 2}
  - {id: 1033, scenario: SignalizedJunctionLeftTurn, seed: 1033, weather: 3}
  - {id: 1034, scenario: SignalizedJunctionLeftTurn, seed: 1034, weather: 4}
  # Overtaking
  - {id: 1040, scenario: ParkedObstacle, seed: 1040, weather: 0}
  - {id: 1041, scenario: ParkedObstacle, seed: 1041, weather: 1}
  - {id: 1042, scenario: ParkedObstacle, seed: 1042, weather: 2}
  - {id: 1043, scenario: ParkedObstacle, seed: 1043, weather: 3}
  - {id: 1044, scenario: ParkedObstacle, seed: 1044, weather: 4}
  - {id: 1050, scenario: ConstructionObstacle, seed: 1050, weather: 0}
  - {id: 1051, scenario: ConstructionObstacle, seed: 1051, weather: 1}
  - {id: 1052, scenario: ConstructionObstacle, seed: 1052, weather: 2}
  - {id: 1053, scenario: ConstructionObstacle, seed: 1053, weather: 3}
  - {id: 1054, scenario: ConstructionObstacle, seed: 1054, weather: 4}
  - {id: 1060, scenario: ParkedObstacleTwoWays, seed: 1060, weather: 0}
  - {id: 1061, scenario: ParkedObstacleTwoWays, seed: 1061, weather: 1}
  - {id: 1062, scenario: ParkedObstacleTwoWays, seed: 1062, weather: 2}
  - {id: 1063, scenario: ParkedObstacleTwoWays, seed: 1063, weather: 3}
  - {id: 1064, scenario: ParkedObstacleTwoWays, seed: 1064, weather: 4}
  - {id: 1070, scenario: AccidentTwoWays, seed: 1070, weather: 0}
  - {id: 1071, scenario: AccidentTwoWays, seed: 1071, weather: 1}
  - {id: 1072, scenario: AccidentTwoWays, seed: 1072, weather: 2}
  - {id: 1073, scenario: AccidentTwoWays, seed: 1073, weather: 3}
  - {id: 1074, scenario: AccidentTwoWays, seed: 1074, weather: 4}
  # Emergency_Brake
  - {id: 1080, scenario: HardBreakRoute, seed: 1080, weather: 0}
  - {id: 1081, scenario: HardBreakRoute, seed: 1081, weather: 1}
  - {id: 1082, scenario: HardBreakRoute, seed: 1082, weather: 2}
  - {id: 1083, scenario: HardBreakRoute, seed: 1083, weather: 3}
  - {id: 1084, scenario: HardBreakRoute, seed: 1084, weather: 4}
  - {id: 1090, scenario: DynamicObjectCrossing, seed: 1090, weather: 0}
  - {id: 1091, scenario: DynamicObjectCrossing, seed: 1091, weather: 1}
  - {id: 1092, scenario: DynamicObjectCrossing, seed: 1092, weather: 2}
  - {id: 1093, scenario: DynamicObjectCrossing, seed: 1093, weather: 3}
  - {id: 1094, scenario: DynamicObjectCrossing, seed: 1094, weather: 4}
  - {id: 1100, scenario: PedestrianCrossing, seed: 1100, weather: 0}
  - {id: 1101, scenario: PedestrianCrossing, seed: 1101, weather: 1}
  - {id: 1102, scenario: PedestrianCrossing, seed: 1102, weather: 2}
  - {id: 1103, scenario: PedestrianCrossing, seed: 1103, weather: 3}
  - {id: 1104, scenario: PedestrianCrossing, seed: 1104, weather: 4}
  - {id: 1110, scenario: StaticCutIn, seed: 1110, weather: 0}
  - {id: 1111, scenario: StaticCutIn, seed: 1111, weather: 1}
  - {id: 1112, scenario: StaticCutIn, seed: 1112, weather: 2}
  - {id: 1113, scenario: StaticCutIn, seed: 1113, weather: 3}
  - {id: 1114, scenario: StaticCutIn, seed: 1114, weather: 4}
  # Give_Way
  - {id: 1120, scenario: YieldToEmergencyVehicle, seed: 1120, weather: 0}
  - {id: 1121, scenario: YieldToEmergencyVehicle, seed: 1121, weather: 1}
  - {id: 1122, scenario: YieldToEmergencyVehicle, seed: 1122, weather: 2}
  - {id: 1123, scenario: YieldToEmergencyVehicle, seed: 1123, weather: 3}
  - {id: 1124, scenario: YieldToEmergencyVehicle, seed: 1124, weather: 4}
  - {id: 1130, scenario: InvadingTurn, seed: 1130, weather: 0}
  - {id: 1131, scenario: InvadingTurn, seed: 1131, weather: 1}
  - {id: 1132, scenario: InvadingTurn, seed: 1132, weather: 2}
  - {id: 1133, scenario: InvadingTurn, seed: 1133, weather: 3}
  - {id: 1134, scenario: InvadingTurn, seed: 1134, weather: 4}
  # Traffic_Signs
  - {id: 1140, scenario: VanillaSignalizedTurnEncounterRedLight, seed: 1140, weather: 0}
  - {id: 1141, scenario: VanillaSignalizedTurnEncounterRedLight, seed: 1141, weather: 1}
  - {id: 1142, scenario: VanillaSignalizedTurnEncounterRedLight, seed: 1142, weather: 2}
  - {id: 1143, scenario: VanillaSignalizedTurnEncounterRedLight, seed: 1143, weather: 3}
  - {id: 1144, scenario: VanillaSignalizedTurnEncounterRedLight, seed: 1144, weather: 4}
  - {id: 1150, scenario: VanillaNonSignalizedTurnEncounterStopsign, seed: 1150, weather: 0}
  - {id: 1151, scenario: VanillaNonSignalizedTurnEncounterStopsign, seed: 1151, weather: 1}
  - {id: 1152, scenario: VanillaNonSignalizedTurnEncounterStopsign, seed: 1152, weather: 2}
  - {id: 1153, scenario: VanillaNonSignalizedTurnEncounterStopsign, seed: 1153, weather: 3}
  - {id: 1154, scenario: VanillaNonSignalizedTurnEncounterStopsign, seed: 1154, weather: 4}
