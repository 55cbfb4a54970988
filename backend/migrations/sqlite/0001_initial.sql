-- the schema before migrations existed (IF NOT EXISTS: a data dir from then adopts it as is)
CREATE TABLE IF NOT EXISTS sessions (
  id TEXT PRIMARY KEY, created_at REAL NOT NULL, updated_at REAL NOT NULL,
  revision INTEGER NOT NULL, state TEXT NOT NULL, body TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS touches (
  session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  phase TEXT NOT NULL, corner TEXT NOT NULL, body TEXT NOT NULL,
  PRIMARY KEY (session_id, phase, corner));
CREATE TABLE IF NOT EXISTS stations (
  session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  phase TEXT NOT NULL, name TEXT NOT NULL, body TEXT NOT NULL,
  PRIMARY KEY (session_id, phase, name));
CREATE TABLE IF NOT EXISTS calibrations (
  id INTEGER PRIMARY KEY AUTOINCREMENT, session_id TEXT, robot_id TEXT NOT NULL,
  camera_id TEXT NOT NULL, name TEXT UNIQUE, accepted_at REAL NOT NULL, accepted_by TEXT,
  method TEXT NOT NULL, lift TEXT NOT NULL, cam2tool TEXT NOT NULL, result TEXT NOT NULL,
  verification TEXT, active INTEGER NOT NULL DEFAULT 0);
CREATE INDEX IF NOT EXISTS calibrations_pair ON calibrations(robot_id, camera_id);
CREATE TABLE IF NOT EXISTS kv (key TEXT PRIMARY KEY, value TEXT NOT NULL);
