-- The questionnaires the research used (seed chapters 2–4, shared/models.md §5) and the
-- curriculum, preloaded as version 1. An instrument in use is versioned, never edited.

INSERT INTO instruments (id, code, version, title, description, scale_min, scale_max, site_id, created_by, created_at_ms) VALUES
 (1, 'clonus-post-test', 1, 'Ankle clonus post-test questionnaire',
  'Seed ch. 2: rated per configuration (seated, supine) after inducing sustained clonus. The seed''s questionnaire has 12 items; the six it names are preloaded, the rest can be added as version 2.', 1, 5, NULL, NULL, 0),
 (2, 'dtr-disclosed', 1, 'Achilles tendon reflex disclosed test',
  'Seed ch. 3: amplitude, responsiveness and duration of the reflex for each DTR level, with the level disclosed.', 1, 5, NULL, NULL, 0),
 (3, 'arm-disclosed-assessment', 1, 'Arm Disclosed Assessment Test',
  'Seed ch. 4: lead-pipe, cogwheel and spasticity behaviours rated with the condition disclosed.', 1, 5, NULL, NULL, 0),
 (4, 'usefulness', 1, 'Usefulness of the trainer',
  'Seed ch. 4: agreement that the trainer is useful for learning the exam.', 1, 5, NULL, NULL, 0);

INSERT INTO scale_labels (instrument_id, value, label) VALUES
 (1, 1, 'Too low'), (1, 2, 'Slightly too low'), (1, 3, 'About right'), (1, 4, 'Slightly too high'), (1, 5, 'Too high'),
 (2, 1, 'Too little'), (2, 2, 'Slightly too little'), (2, 3, 'About right'), (2, 4, 'Slightly too much'), (2, 5, 'Too much'),
 (3, 1, 'Too little'), (3, 2, 'Slightly too little'), (3, 3, 'About right'), (3, 4, 'Slightly too much'), (3, 5, 'Too much'),
 (4, 1, 'Strongly disagree'), (4, 2, 'Disagree'), (4, 3, 'Neutral'), (4, 4, 'Agree'), (4, 5, 'Strongly agree');

INSERT INTO instrument_items (instrument_id, position, code, prompt, item_group, required) VALUES
 (1, 1, 'df-velocity-threshold', 'Dorsiflexion velocity needed to trigger clonus', 'clonus', 1),
 (1, 2, 'sustaining-torque-threshold', 'Dorsiflexion torque needed to sustain clonus', 'clonus', 1),
 (1, 3, 'oscillation-frequency', 'Frequency of the clonus oscillation', 'clonus', 1),
 (1, 4, 'oscillation-amplitude', 'Amplitude of the clonus oscillation', 'clonus', 1),
 (1, 5, 'resistance-torque-magnitude', 'Magnitude of the resistance torque', 'clonus', 1),
 (1, 6, 'mean-oscillation-position', 'Mean position of the oscillation', 'clonus', 1),

 (2, 1, 'dtr-2-amplitude', 'DTR 2: amplitude of the reflex', 'dtr-2', 1),
 (2, 2, 'dtr-2-responsiveness', 'DTR 2: responsiveness (delay after the tap)', 'dtr-2', 1),
 (2, 3, 'dtr-2-duration', 'DTR 2: duration of the reflex', 'dtr-2', 1),
 (2, 4, 'dtr-3-amplitude', 'DTR 3: amplitude of the reflex', 'dtr-3', 1),
 (2, 5, 'dtr-3-responsiveness', 'DTR 3: responsiveness (delay after the tap)', 'dtr-3', 1),
 (2, 6, 'dtr-3-duration', 'DTR 3: duration of the reflex', 'dtr-3', 1),
 (2, 7, 'dtr-4-amplitude', 'DTR 4: amplitude of the reflex', 'dtr-4', 1),
 (2, 8, 'dtr-4-responsiveness', 'DTR 4: responsiveness (delay after the tap)', 'dtr-4', 1),
 (2, 9, 'dtr-4-duration', 'DTR 4: duration of the reflex', 'dtr-4', 1),

 (3, 1, 'lr-resistance-magnitude', 'Lead-pipe rigidity: magnitude of the resistance', 'lead-pipe', 1),
 (3, 2, 'lr-range-of-motion', 'Lead-pipe rigidity: range of motion', 'lead-pipe', 1),
 (3, 3, 'cr-frequency', 'Cogwheel rigidity: frequency of the ratchet', 'cogwheel', 1),
 (3, 4, 'cr-magnitude', 'Cogwheel rigidity: magnitude of the ratchet', 'cogwheel', 1),
 (3, 5, 'sp-catch-angle', 'Spasticity: angle of the catch', 'spasticity', 1),
 (3, 6, 'sp-catch-tone', 'Spasticity: tone of the catch', 'spasticity', 1),
 (3, 7, 'sp-release-tone', 'Spasticity: tone of the release', 'spasticity', 1),
 (3, 8, 'sp-post-catch-tone', 'Spasticity: tone after the catch', 'spasticity', 1),
 (3, 9, 'sp-range-of-motion', 'Spasticity: range of motion', 'spasticity', 1),

 (4, 1, 'useful-for-learning', 'The trainer is useful for learning this examination', NULL, 1);

INSERT INTO curriculum_modules (id, code, title, trainer, position, description) VALUES
 (1, 'ankle-clonus', 'Ankle clonus', 'ankle', 1,
  'Trigger and sustain ankle clonus: fast dorsiflexion above the velocity threshold, then hold the sustaining torque.'),
 (2, 'ankle-dtr', 'Achilles tendon reflex grading', 'ankle', 2,
  'Tap the Achilles tendon correctly and grade the reflex DTR 2–4.'),
 (3, 'arm-tone', 'Arm tone: rigidity and spasticity', 'arm', 3,
  'Tell lead-pipe rigidity, cogwheel rigidity and biceps/triceps spasticity apart at every severity.');

INSERT INTO mastery_criteria (module_id, code, description, metric, protocol, threshold) VALUES
 (1, 'practice', 'At least 10 practice trials on the ankle trainer', 'practice_trials', NULL, 10),
 (1, 'sustained', 'Sustained clonus induced at least 3 times in a clonus-induction test', 'sustained_clonus', 'clonus-induction', 3),
 (2, 'practice', 'At least 10 practice trials on the ankle trainer', 'practice_trials', NULL, 10),
 (2, 'blind', 'At least 80 % agreement in a blind DTR test', 'test_agreement_pct', 'dtr-blind', 80),
 (3, 'practice', 'At least 20 practice trials on the arm trainer', 'practice_trials', NULL, 20),
 (3, 'classification', 'At least 87 % of conditions classified correctly in a classification test', 'test_agreement_pct', 'arm-classification', 87);
