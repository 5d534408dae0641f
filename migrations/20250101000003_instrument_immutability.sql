-- An instrument that has responses is versioned, never edited: refuse changes to it, its
-- items and its scale labels at the database level too.

CREATE TRIGGER instruments_immutable_once_answered
BEFORE UPDATE ON instruments
WHEN EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = OLD.id)
BEGIN
    SELECT RAISE(ABORT, 'instrument has responses and cannot change; create a new version');
END;

CREATE TRIGGER instrument_items_immutable_once_answered
BEFORE UPDATE ON instrument_items
WHEN EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = OLD.instrument_id)
BEGIN
    SELECT RAISE(ABORT, 'instrument has responses and cannot change; create a new version');
END;

CREATE TRIGGER instrument_items_fixed_once_answered
BEFORE DELETE ON instrument_items
WHEN EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = OLD.instrument_id)
BEGIN
    SELECT RAISE(ABORT, 'instrument has responses and cannot change; create a new version');
END;

CREATE TRIGGER instrument_items_no_additions_once_answered
BEFORE INSERT ON instrument_items
WHEN EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = NEW.instrument_id)
BEGIN
    SELECT RAISE(ABORT, 'instrument has responses and cannot change; create a new version');
END;

CREATE TRIGGER scale_labels_immutable_once_answered
BEFORE UPDATE ON scale_labels
WHEN EXISTS (SELECT 1 FROM questionnaire_responses r WHERE r.instrument_id = OLD.instrument_id)
BEGIN
    SELECT RAISE(ABORT, 'instrument has responses and cannot change; create a new version');
END;

-- The audit log is append-only.
CREATE TRIGGER audit_log_append_only_update
BEFORE UPDATE ON audit_log
BEGIN
    SELECT RAISE(ABORT, 'the audit log is append-only');
END;

CREATE TRIGGER audit_log_append_only_delete
BEFORE DELETE ON audit_log
BEGIN
    SELECT RAISE(ABORT, 'the audit log is append-only');
END;
