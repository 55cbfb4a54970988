-- which cell wrote a session / accepted a calibration; the registry's audit; at most one
-- active calibration per (robot, camera), enforced by the database
ALTER TABLE sessions ADD COLUMN cell_id TEXT;
ALTER TABLE calibrations ADD COLUMN cell_id TEXT;
CREATE TABLE audit (
  id INTEGER PRIMARY KEY AUTOINCREMENT, at REAL NOT NULL, cell_id TEXT,
  action TEXT NOT NULL, actor TEXT, calibration_id INTEGER, session_id TEXT,
  robot_id TEXT, camera_id TEXT, detail TEXT);
CREATE INDEX audit_pair ON audit(robot_id, camera_id);
CREATE UNIQUE INDEX calibrations_one_active ON calibrations(robot_id, camera_id)
  WHERE active = 1;
