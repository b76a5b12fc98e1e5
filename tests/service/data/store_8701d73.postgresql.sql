--
-- PostgreSQL database dump
--

\restrict 5b2gmLsPgEBnmsui1Tl3m7qkeEOhBh4FI210IyMTeVsNpK42HvVL8e7hK5WBa1x

-- Dumped from database version 15.18 (Debian 15.18-0+deb12u1)
-- Dumped by pg_dump version 15.18 (Debian 15.18-0+deb12u1)

SET statement_timeout = 0;
SET lock_timeout = 0;
SET idle_in_transaction_session_timeout = 0;
SET client_encoding = 'UTF8';
SET standard_conforming_strings = on;
SELECT pg_catalog.set_config('search_path', '', false);
SET check_function_bodies = false;
SET xmloption = content;
SET client_min_messages = warning;
SET row_security = off;

SET default_tablespace = '';

SET default_table_access_method = heap;

--
-- Name: read_tokens; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.read_tokens (
    token_id character varying(32) NOT NULL,
    token_hash character varying(64) NOT NULL,
    vessel_id character varying(64),
    label character varying(200),
    created_at double precision NOT NULL
);


--
-- Name: targets; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.targets (
    vessel_id character varying(64) NOT NULL,
    target_id character varying(64) NOT NULL,
    t double precision NOT NULL,
    x double precision NOT NULL,
    y double precision NOT NULL,
    sog_mps double precision NOT NULL,
    cog_rad double precision NOT NULL,
    length_m double precision NOT NULL,
    name character varying(64),
    received_at double precision NOT NULL
);


--
-- Name: telemetry; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.telemetry (
    vessel_id character varying(64) NOT NULL,
    t double precision NOT NULL,
    x double precision NOT NULL,
    y double precision NOT NULL,
    psi double precision NOT NULL,
    u double precision NOT NULL,
    v double precision NOT NULL,
    r double precision NOT NULL,
    tau_u double precision NOT NULL,
    tau_r double precision NOT NULL,
    received_at double precision NOT NULL,
    u_w double precision,
    v_w double precision,
    wind_speed_mps double precision,
    wind_angle_rad double precision
);


--
-- Name: twin_revisions; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.twin_revisions (
    vessel_id character varying(64) NOT NULL,
    revision integer NOT NULL,
    updated_at double precision NOT NULL,
    t_s double precision,
    body json NOT NULL
);


--
-- Name: vessels; Type: TABLE; Schema: public; Owner: -
--

CREATE TABLE public.vessels (
    vessel_id character varying(64) NOT NULL,
    name character varying(200),
    model character varying(32) NOT NULL,
    params json NOT NULL,
    token_hash character varying(64) NOT NULL,
    route json,
    created_at double precision NOT NULL,
    origin json
);


--
-- Data for Name: read_tokens; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.read_tokens VALUES ('aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa', 'readhash-legacy-1', 'legacy-1', 'bridge display', 1797583745.8468034);
INSERT INTO public.read_tokens VALUES ('bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb', 'readhash-fleet', NULL, NULL, 1797583745.849429);


--
-- Data for Name: targets; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.targets VALUES ('legacy-1', '257000001', 2, 100, -50, 3.5, 1.2, 24, 'FERRY', 1797583745.8427296);


--
-- Data for Name: telemetry; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.telemetry VALUES ('legacy-1', 1, 2, -1, 0.1, 5, 0, 0, 3000, 0, 1797583745.8326294, NULL, NULL, NULL, NULL);
INSERT INTO public.telemetry VALUES ('legacy-1', 1.5, 3, -1.5, 0.1, 5, 0, 0, 3000, 0, 1797583745.8326294, NULL, NULL, NULL, NULL);
INSERT INTO public.telemetry VALUES ('legacy-1', 2, 4, -2, 0.1, 5, 0.1, 0.01, 3000, 10, 1797583745.8326294, 4.8, 0.2, 7.5, -1.25);
INSERT INTO public.telemetry VALUES ('legacy-1', 2.5, 5, -2.5, 0.1, 5, 0.1, 0.01, 3000, 10, 1797583745.8326294, 4.9, NULL, NULL, NULL);


--
-- Data for Name: twin_revisions; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.twin_revisions VALUES ('legacy-1', 1, 1797583745.8272479, NULL, '{"params": {"m11": 3980.0, "m22": 3980.0, "m23": 0.0, "m32": 0.0, "m33": 19703.0, "d_l_u": 50.0, "d_l_v": 200.0, "d_l_r": 1281.0, "d_q_u": 135.0, "d_q_v": 2000.0, "d_q_r": 0.0, "d_c_u": 0.0, "d_c_v": 0.0, "d_c_r": 3224.0}, "weights": {"Q": [0.0, 0.0, 8.0, 1.0, 0.0, 40.0], "R": [0.05, 0.5], "W": [0.0, 0.0, 2.0, 0.5, 0.0, 10.0]}, "disturbance_estimate": [0.0, 0.0, 0.0], "estimator": "nominal", "uncertainty": null, "prediction_error": {}, "drift_detected": false, "t_s": null, "last_estimation_t_s": null, "reference_error_m": null, "window_start_t_s": null, "candidates": {}, "pending": null, "environment": {"current": {"north_mps": 0.0, "east_mps": 0.0, "std_mps": 0.0}, "wind": null, "wind_coefficients": {"c_x": 0.7, "c_y": 0.8, "c_n": 0.1, "frontal_area_m2": 4.0, "lateral_area_m2": 12.0, "length_m": 8.45}, "bias_force": [0.0, 0.0, 0.0], "wave_drift": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}, "posterior": null}');
INSERT INTO public.twin_revisions VALUES ('legacy-1', 2, 1797583745.8380156, 2.5, '{"params": {"m11": 3980.0, "m22": 3980.0, "m23": 0.0, "m32": 0.0, "m33": 19703.0, "d_l_u": 50.0, "d_l_v": 200.0, "d_l_r": 1281.0, "d_q_u": 135.0, "d_q_v": 2000.0, "d_q_r": 0.0, "d_c_u": 0.0, "d_c_v": 0.0, "d_c_r": 3224.0}, "weights": {"Q": [0.0, 0.0, 8.0, 1.0, 0.0, 40.0], "R": [0.05, 0.5], "W": [0.0, 0.0, 2.0, 0.5, 0.0, 10.0]}, "disturbance_estimate": [0.0, 0.0, 0.0], "estimator": "nominal", "uncertainty": null, "prediction_error": {}, "drift_detected": false, "t_s": null, "last_estimation_t_s": null, "reference_error_m": null, "window_start_t_s": null, "candidates": {}, "pending": null, "environment": {"current": {"north_mps": 0.0, "east_mps": 0.0, "std_mps": 0.0}, "wind": null, "wind_coefficients": {"c_x": 0.7, "c_y": 0.8, "c_n": 0.1, "frontal_area_m2": 4.0, "lateral_area_m2": 12.0, "length_m": 8.45}, "bias_force": [0.0, 0.0, 0.0], "wave_drift": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}, "posterior": null, "position": {"x": 5.0, "y": -2.5, "psi": 0.1}}');


--
-- Data for Name: vessels; Type: TABLE DATA; Schema: public; Owner: -
--

INSERT INTO public.vessels VALUES ('legacy-1', 'Old Store', 'telemetron', '{"m11": 3980.0, "m22": 3980.0, "m23": 0.0, "m32": 0.0, "m33": 19703.0, "d_l_u": 50.0, "d_l_v": 200.0, "d_l_r": 1281.0, "d_q_u": 135.0, "d_q_v": 2000.0, "d_q_r": 0.0, "d_c_u": 0.0, "d_c_v": 0.0, "d_c_r": 3224.0}', 'gatewayhash-legacy-1', 'null', 1797583745.8272479, '{"lat": 63.4305, "lon": 10.3951}');


--
-- Name: read_tokens read_tokens_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.read_tokens
    ADD CONSTRAINT read_tokens_pkey PRIMARY KEY (token_id);


--
-- Name: targets targets_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.targets
    ADD CONSTRAINT targets_pkey PRIMARY KEY (vessel_id, target_id);


--
-- Name: telemetry telemetry_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.telemetry
    ADD CONSTRAINT telemetry_pkey PRIMARY KEY (vessel_id, t);


--
-- Name: twin_revisions twin_revisions_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.twin_revisions
    ADD CONSTRAINT twin_revisions_pkey PRIMARY KEY (vessel_id, revision);


--
-- Name: vessels vessels_pkey; Type: CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.vessels
    ADD CONSTRAINT vessels_pkey PRIMARY KEY (vessel_id);


--
-- Name: ix_read_tokens_token_hash; Type: INDEX; Schema: public; Owner: -
--

CREATE UNIQUE INDEX ix_read_tokens_token_hash ON public.read_tokens USING btree (token_hash);


--
-- Name: ix_vessels_token_hash; Type: INDEX; Schema: public; Owner: -
--

CREATE UNIQUE INDEX ix_vessels_token_hash ON public.vessels USING btree (token_hash);


--
-- Name: read_tokens read_tokens_vessel_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.read_tokens
    ADD CONSTRAINT read_tokens_vessel_id_fkey FOREIGN KEY (vessel_id) REFERENCES public.vessels(vessel_id) ON DELETE CASCADE;


--
-- Name: targets targets_vessel_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.targets
    ADD CONSTRAINT targets_vessel_id_fkey FOREIGN KEY (vessel_id) REFERENCES public.vessels(vessel_id) ON DELETE CASCADE;


--
-- Name: telemetry telemetry_vessel_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.telemetry
    ADD CONSTRAINT telemetry_vessel_id_fkey FOREIGN KEY (vessel_id) REFERENCES public.vessels(vessel_id) ON DELETE CASCADE;


--
-- Name: twin_revisions twin_revisions_vessel_id_fkey; Type: FK CONSTRAINT; Schema: public; Owner: -
--

ALTER TABLE ONLY public.twin_revisions
    ADD CONSTRAINT twin_revisions_vessel_id_fkey FOREIGN KEY (vessel_id) REFERENCES public.vessels(vessel_id) ON DELETE CASCADE;


--
-- PostgreSQL database dump complete
--

\unrestrict 5b2gmLsPgEBnmsui1Tl3m7qkeEOhBh4FI210IyMTeVsNpK42HvVL8e7hK5WBa1x

