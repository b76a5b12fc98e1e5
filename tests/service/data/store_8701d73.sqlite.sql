BEGIN TRANSACTION;
CREATE TABLE read_tokens (
	token_id VARCHAR(32) NOT NULL, 
	token_hash VARCHAR(64) NOT NULL, 
	vessel_id VARCHAR(64), 
	label VARCHAR(200), 
	created_at FLOAT NOT NULL, 
	PRIMARY KEY (token_id), 
	FOREIGN KEY(vessel_id) REFERENCES vessels (vessel_id) ON DELETE CASCADE
);
INSERT INTO "read_tokens" VALUES('aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa','readhash-legacy-1','legacy-1','bridge display',1.79758374428096699714e+09);
INSERT INTO "read_tokens" VALUES('bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb','readhash-fleet',NULL,NULL,1.79758374428263378148e+09);
CREATE TABLE targets (
	vessel_id VARCHAR(64) NOT NULL, 
	target_id VARCHAR(64) NOT NULL, 
	t FLOAT NOT NULL, 
	x FLOAT NOT NULL, 
	y FLOAT NOT NULL, 
	sog_mps FLOAT NOT NULL, 
	cog_rad FLOAT NOT NULL, 
	length_m FLOAT NOT NULL, 
	name VARCHAR(64), 
	received_at FLOAT NOT NULL, 
	PRIMARY KEY (vessel_id, target_id), 
	FOREIGN KEY(vessel_id) REFERENCES vessels (vessel_id) ON DELETE CASCADE
);
INSERT INTO "targets" VALUES('legacy-1','257000001',2.0,100.0,-50.0,3.5,1.2,24.0,'FERRY',1.79758374427767682072e+09);
CREATE TABLE telemetry (
	vessel_id VARCHAR(64) NOT NULL, 
	t FLOAT NOT NULL, 
	x FLOAT NOT NULL, 
	y FLOAT NOT NULL, 
	psi FLOAT NOT NULL, 
	u FLOAT NOT NULL, 
	v FLOAT NOT NULL, 
	r FLOAT NOT NULL, 
	tau_u FLOAT NOT NULL, 
	tau_r FLOAT NOT NULL, 
	received_at FLOAT NOT NULL, 
	u_w FLOAT, 
	v_w FLOAT, 
	wind_speed_mps FLOAT, 
	wind_angle_rad FLOAT, 
	PRIMARY KEY (vessel_id, t), 
	FOREIGN KEY(vessel_id) REFERENCES vessels (vessel_id) ON DELETE CASCADE
)
 WITHOUT ROWID

;
INSERT INTO "telemetry" VALUES('legacy-1',1.0,2.0,-1.0,0.1,5.0,0.0,0.0,3000.0,0.0,1.79758374427306890494e+09,NULL,NULL,NULL,NULL);
INSERT INTO "telemetry" VALUES('legacy-1',1.5,3.0,-1.5,0.1,5.0,0.0,0.0,3000.0,0.0,1.79758374427306890494e+09,NULL,NULL,NULL,NULL);
INSERT INTO "telemetry" VALUES('legacy-1',2.0,4.0,-2.0,0.1,5.0,0.1,0.01,3000.0,10.0,1.79758374427306890494e+09,4.8,0.2,7.5,-1.25);
INSERT INTO "telemetry" VALUES('legacy-1',2.5,5.0,-2.5,0.1,5.0,0.1,0.01,3000.0,10.0,1.79758374427306890494e+09,4.9,NULL,NULL,NULL);
CREATE TABLE twin_revisions (
	vessel_id VARCHAR(64) NOT NULL, 
	revision INTEGER NOT NULL, 
	updated_at FLOAT NOT NULL, 
	t_s FLOAT, 
	body JSON NOT NULL, 
	PRIMARY KEY (vessel_id, revision), 
	FOREIGN KEY(vessel_id) REFERENCES vessels (vessel_id) ON DELETE CASCADE
);
INSERT INTO "twin_revisions" VALUES('legacy-1',1,1.79758374426899838454e+09,NULL,'{"params": {"m11": 3980.0, "m22": 3980.0, "m23": 0.0, "m32": 0.0, "m33": 19703.0, "d_l_u": 50.0, "d_l_v": 200.0, "d_l_r": 1281.0, "d_q_u": 135.0, "d_q_v": 2000.0, "d_q_r": 0.0, "d_c_u": 0.0, "d_c_v": 0.0, "d_c_r": 3224.0}, "weights": {"Q": [0.0, 0.0, 8.0, 1.0, 0.0, 40.0], "R": [0.05, 0.5], "W": [0.0, 0.0, 2.0, 0.5, 0.0, 10.0]}, "disturbance_estimate": [0.0, 0.0, 0.0], "estimator": "nominal", "uncertainty": null, "prediction_error": {}, "drift_detected": false, "t_s": null, "last_estimation_t_s": null, "reference_error_m": null, "window_start_t_s": null, "candidates": {}, "pending": null, "environment": {"current": {"north_mps": 0.0, "east_mps": 0.0, "std_mps": 0.0}, "wind": null, "wind_coefficients": {"c_x": 0.7, "c_y": 0.8, "c_n": 0.1, "frontal_area_m2": 4.0, "lateral_area_m2": 12.0, "length_m": 8.45}, "bias_force": [0.0, 0.0, 0.0], "wave_drift": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}, "posterior": null}');
INSERT INTO "twin_revisions" VALUES('legacy-1',2,1.79758374427375745775e+09,2.5,'{"params": {"m11": 3980.0, "m22": 3980.0, "m23": 0.0, "m32": 0.0, "m33": 19703.0, "d_l_u": 50.0, "d_l_v": 200.0, "d_l_r": 1281.0, "d_q_u": 135.0, "d_q_v": 2000.0, "d_q_r": 0.0, "d_c_u": 0.0, "d_c_v": 0.0, "d_c_r": 3224.0}, "weights": {"Q": [0.0, 0.0, 8.0, 1.0, 0.0, 40.0], "R": [0.05, 0.5], "W": [0.0, 0.0, 2.0, 0.5, 0.0, 10.0]}, "disturbance_estimate": [0.0, 0.0, 0.0], "estimator": "nominal", "uncertainty": null, "prediction_error": {}, "drift_detected": false, "t_s": null, "last_estimation_t_s": null, "reference_error_m": null, "window_start_t_s": null, "candidates": {}, "pending": null, "environment": {"current": {"north_mps": 0.0, "east_mps": 0.0, "std_mps": 0.0}, "wind": null, "wind_coefficients": {"c_x": 0.7, "c_y": 0.8, "c_n": 0.1, "frontal_area_m2": 4.0, "lateral_area_m2": 12.0, "length_m": 8.45}, "bias_force": [0.0, 0.0, 0.0], "wave_drift": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}, "posterior": null, "position": {"x": 5.0, "y": -2.5, "psi": 0.1}}');
CREATE TABLE vessels (
	vessel_id VARCHAR(64) NOT NULL, 
	name VARCHAR(200), 
	model VARCHAR(32) NOT NULL, 
	params JSON NOT NULL, 
	token_hash VARCHAR(64) NOT NULL, 
	route JSON, 
	created_at FLOAT NOT NULL, 
	origin JSON, 
	PRIMARY KEY (vessel_id)
);
INSERT INTO "vessels" VALUES('legacy-1','Old Store','telemetron','{"m11": 3980.0, "m22": 3980.0, "m23": 0.0, "m32": 0.0, "m33": 19703.0, "d_l_u": 50.0, "d_l_v": 200.0, "d_l_r": 1281.0, "d_q_u": 135.0, "d_q_v": 2000.0, "d_q_r": 0.0, "d_c_u": 0.0, "d_c_v": 0.0, "d_c_r": 3224.0}','gatewayhash-legacy-1','null',1.79758374426899838454e+09,'{"lat": 63.4305, "lon": 10.3951}');
CREATE UNIQUE INDEX ix_vessels_token_hash ON vessels (token_hash);
CREATE UNIQUE INDEX ix_read_tokens_token_hash ON read_tokens (token_hash);
COMMIT;
