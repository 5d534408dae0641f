-- Issue 21. A study can be sample data: made at a demo's first start by simulated trainees on
-- the simulated trainers (`cargo xtask demo`, the `sample` program), shown labelled as such in
-- the web app, and never federated. Existing studies are real ones.
ALTER TABLE studies ADD COLUMN sample INTEGER NOT NULL DEFAULT 0 CHECK (sample IN (0, 1));

-- A session can run on a named behaviour set (the research's Day 1 and Day 2 clonus sets are
-- compared this way); null: the trainer's default, as before.
ALTER TABLE practice_sessions ADD COLUMN parameter_set TEXT;

-- The preloaded texts cite the research by name, not as "seed ch. N". An instrument that has
-- responses is immutable (migration 3): those keep their text, and their next version gets it.
UPDATE instruments SET description =
  'From chapter 2 of the research, “Development and Validation of Lower- and Upper-Extremity Robotic Medical Education Task Trainers for Neurologic Exams”: rated per configuration (seated, supine) after inducing sustained clonus. The research''s questionnaire has 12 items; the six it names are preloaded, the rest can be added as version 2.'
 WHERE id = 1 AND description LIKE 'Seed ch.%'
   AND NOT EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = 1);
UPDATE instruments SET description =
  'From chapter 3 of the research, “Development and Validation of Lower- and Upper-Extremity Robotic Medical Education Task Trainers for Neurologic Exams”: amplitude, responsiveness and duration of the reflex for each DTR level, with the level disclosed.'
 WHERE id = 2 AND description LIKE 'Seed ch.%'
   AND NOT EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = 2);
UPDATE instruments SET description =
  'From chapter 4 of the research, “Development and Validation of Lower- and Upper-Extremity Robotic Medical Education Task Trainers for Neurologic Exams”: lead-pipe, cogwheel and spasticity behaviours rated with the condition disclosed.'
 WHERE id = 3 AND description LIKE 'Seed ch.%'
   AND NOT EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = 3);
UPDATE instruments SET description =
  'From chapter 4 of the research, “Development and Validation of Lower- and Upper-Extremity Robotic Medical Education Task Trainers for Neurologic Exams”: agreement that the trainer is useful for learning the exam.'
 WHERE id = 4 AND description LIKE 'Seed ch.%'
   AND NOT EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = 4);

UPDATE curriculum_modules SET description = replace(description, ' (seed ch. 2).', ' (chapter 2 of the research).') WHERE description LIKE '%(seed ch. 2).';
UPDATE curriculum_modules SET description = replace(description, ' (seed ch. 3).', ' (chapter 3 of the research).') WHERE description LIKE '%(seed ch. 3).';
UPDATE curriculum_modules SET description = replace(description, ' (seed ch. 4).', ' (chapter 4 of the research).') WHERE description LIKE '%(seed ch. 4).';
